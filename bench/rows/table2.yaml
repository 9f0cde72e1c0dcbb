# Table 2 of the paper: the same rows with the ACT decoder (ACT, MAE-ACT, MAE-Select with ACT).
order: 2
title: "Table 2: the ACT decoder"
rows:
  - {each: {camera: cameras}, key: "act_{camera}", method: act, label: ACT, views: ["{camera}"], column: "{camera}"}
  - {key: act_both, method: act, label: ACT, views: all, column: both}
  - {each: {camera: cameras}, key: "mae_act_{camera}", method: mae_act, label: MAE-ACT, views: ["{camera}"], column: "{camera}"}
  - {key: mae_act_both, method: mae_act, label: MAE-ACT, views: all, column: both}
  - {key: mae_select_act, method: mae_select, label: MAE-Select (ACT), views: select, column: select, args: ["@act"]}
