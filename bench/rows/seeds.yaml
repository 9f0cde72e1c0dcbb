# The same configurations trained from another seed (weights, batch order, noise draws; the episode
# split and the evaluation seeds stay): how far one row's result moves by training chance alone.
# Seed 1 first for every row: its rows ran first, and their keys stay. (New work trains a row at
# several seeds with `--train-seeds` instead; these rows predate it.)
order: 8
title: "The same rows from another training seed (issue 18)"
twins_from: [table1, selection]
rows:
  - each:
      seed: [1, 2]
      twin:
        - "mae_diffusion_{camera}"
        - mae_select_cf_all_per_view
        - mae_select_cf_all_per_view_indep
        - mae_select_cf_all_per_view_indep_s2
        - "mae_diffusion_{camera}_pairs"
    twin: "{twin}"
    key: "{twin}_seed{seed}"
    label: "{label}, training seed {seed}"
    args: ["@args", "--seed_everything={seed}"]
