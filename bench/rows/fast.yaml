# The frozen-MV-MAE fast path against the paper's path (issue 19): MAE-Diffusion on each camera, and
# the selection table's rows that have a frozen twin (no L_MAE and no phi to train on this path, so
# the rows that change those have none). `twin: <key>` starts from that row of `twins_from`;
# `{label}` is its label and `@args` its arguments.
order: 7
title: "The frozen-MV-MAE fast path against the paper's path (issue 19)"
twins_from: [selection]
rows:
  - {each: {camera: cameras}, key: "f_mae_diffusion_{camera}", method: mae_diffusion, label: "MAE-Diffusion [frozen MV-MAE]", views: ["{camera}"], column: "{camera}", args: ["@fast"]}
  - {each: {twin: [mae_agnostic, mae_agnostic_mark, mae_agnostic_t, mae_agnostic_heads]}, twin: "{twin}", key: "f_{twin}", label: "{label} [frozen MV-MAE]", args: ["@fast", "@unused", "@args"]}
  - {each: {twin: [mae_select_cf, mae_select_cf_heads, mae_select_cf_all, mae_select_ctx]}, twin: "{twin}", key: "f_{twin}", label: "{label} [frozen MV-MAE]", args: ["@fast", "@args"]}
