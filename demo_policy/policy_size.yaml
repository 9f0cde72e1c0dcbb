# The demo's committed policy (laid over configs/box_in_bin_mae_select.yaml + configs/cpu.yaml):
# bench/repro_cpu.yaml's policy size for box_in_bin (chunk 20, batch 32, no random crop, state
# dropout 0.5, the diffusion decoder predicting the clean chunk without dropout, the selector at the
# MV-MAE's width) and the row mae_select_cf_heads of bench/results/repro_box_in_bin.json (the
# counterfactual selector objective, one decoder per camera: 17/50 there after 10 epochs), trained
# 4 epochs instead of 10 (stage two from epoch 2) so that it fits 40 minutes on one loaded thread.
trainer: {max_epochs: 4, limit_train_batches: null, limit_val_batches: 4, enable_progress_bar: false}
model:
  init_args:
    state_dropout: 0.5
    objective: counterfactual
    decoder_per_view: true
    decoder:
      init_args: {prediction_type: sample, dropout: 0.0}
    selector:
      init_args: {hidden: 64, heads: 4, depth: 2}
data:
  init_args: {image_size: 72, crop_size: 64, random_crop: false, chunk_size: 20, batch_size: 32, num_workers: 0,
    episodes: 50}
