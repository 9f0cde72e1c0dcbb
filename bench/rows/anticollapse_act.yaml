# MAE-Select with the ACT decoder and each anti-collapse option (item 3 of issue 7).
order: 5
title: "MAE-Select (ACT) with each anti-collapse option (item 3 of issue 7)"
rows:
  - {key: mae_select_act_gumbel, method: mae_select, label: MAE-Select (ACT) + Gumbel noise, views: select, column: select, args: ["@act", "--model.init_args.gumbel=true"]}
  - {key: mae_select_act_eps, method: mae_select, label: MAE-Select (ACT) + epsilon-random view (0.1), views: select, column: select, args: ["@act", "--model.init_args.epsilon=0.1"]}
  - {key: mae_select_act_entropy, method: mae_select, label: MAE-Select (ACT) + usage-entropy bonus (0.1), views: select, column: select, args: ["@act", "--model.init_args.entropy_weight=0.1"]}
  - {key: mae_select_act_balance, method: mae_select, label: MAE-Select (ACT) + load-balance loss (0.1), views: select, column: select, args: ["@act", "--model.init_args.balance_weight=0.1"]}
