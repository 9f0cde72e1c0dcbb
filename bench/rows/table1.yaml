# Table 1 of the paper: Diffusion Policy and MAE-Diffusion on each of the task's cameras and on both,
# and MAE-Select (trained on both, one camera a chunk at test time).
#
# A row: key (unique within a task: the run's folder), method (configs/<task>_<method>.yaml), label
# (the table's row label), views (a list of cameras; `all`: every camera of the task; `select`: the
# policy chooses), column, and optionally args (extra `cli.py fit` arguments), evals (cameras to
# force, one evaluation each; `all`: every camera) and table (another table's row, run once).
# `each: {camera: cameras}` repeats a row for every camera of the task, `{camera}` filled in; `@name`
# in args stands for the list `groups.name` (bench/rows/groups.yaml). See bench/rows.py.
order: 1
title: "Table 1: Diffusion Policy, MAE-Diffusion and MAE-Select"
rows:
  - {each: {camera: cameras}, key: "dp_{camera}", method: dp, label: Diffusion Policy, views: ["{camera}"], column: "{camera}"}
  - {key: dp_both, method: dp, label: Diffusion Policy, views: all, column: both}
  - {each: {camera: cameras}, key: "mae_diffusion_{camera}", method: mae_diffusion, label: MAE-Diffusion, views: ["{camera}"], column: "{camera}"}
  - {key: mae_diffusion_both, method: mae_diffusion, label: MAE-Diffusion, views: all, column: both}
  - {key: mae_select, method: mae_select, label: MAE-Select, views: select, column: select}
