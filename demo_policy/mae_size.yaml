# Stage 0 of the demo's committed policy (laid over configs/mae/box_in_bin.yaml + configs/mae/cpu.yaml):
# bench/repro_cpu.yaml's MV-MAE size (every batch of 50 episodes, batch 32) with 8 epochs instead of
# its 20, so the whole training fits an hour on one thread.
trainer: {max_epochs: 8, limit_train_batches: null, limit_val_batches: 4, enable_progress_bar: false}
data:
  init_args: {image_size: 72, crop_size: 64, batch_size: 32, num_workers: 0, episodes: 50}
