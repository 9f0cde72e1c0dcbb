# MAE-Select with each of the selector's anti-collapse options (item 3 of issue 7), one row each.
order: 4
title: "MAE-Select's anti-collapse options (item 3 of issue 7)"
rows:
  - {key: mae_select_gumbel, method: mae_select, label: MAE-Select + Gumbel noise, views: select, column: select, args: ["--model.init_args.gumbel=true"]}
  - {key: mae_select_eps, method: mae_select, label: MAE-Select + epsilon-random view (0.1), views: select, column: select, args: ["--model.init_args.epsilon=0.1"]}
  - {key: mae_select_entropy, method: mae_select, label: MAE-Select + usage-entropy bonus (0.1), views: select, column: select, args: ["--model.init_args.entropy_weight=0.1"]}
  - {key: mae_select_balance, method: mae_select, label: MAE-Select + load-balance loss (0.1), views: select, column: select, args: ["--model.init_args.balance_weight=0.1"]}
