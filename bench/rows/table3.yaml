# Table 3 of the paper: MAE-Encoder (the MV-MAE encoder's features only) on each camera and both. Its
# MAE-Diffusion rows are Table 1's (the same runs, trained once: `table: table1`).
order: 3
title: "Table 3: MAE-Encoder against MAE-Diffusion"
rows:
  - {each: {camera: cameras}, key: "mae_encoder_{camera}", method: mae_encoder, label: MAE-Encoder, views: ["{camera}"], column: "{camera}"}
  - {key: mae_encoder_both, method: mae_encoder, label: MAE-Encoder, views: all, column: both}
  - {each: {camera: cameras}, key: "mae_diffusion_{camera}", table: table1, method: mae_diffusion, label: MAE-Diffusion, views: ["{camera}"], column: "{camera}"}
  - {key: mae_diffusion_both, table: table1, method: mae_diffusion, label: MAE-Diffusion, views: all, column: both}
