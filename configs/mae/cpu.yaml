# CPU-size overlay for any configs/mae/<task>.yaml: a tiny MV-MAE that trains in a minute or two on
# 2 cores (64x64 images, patch 8, width 64, 2-layer encoder, 1-layer decoder, 4 episodes, 3 epochs of 20 steps).
#   python cli.py fit --config configs/mae/box_in_bin.yaml --config configs/mae/cpu.yaml
# The episodes are rendered at 64 px into the task config's data_dir (data/<task>) when it is empty;
# keep paper-size data apart with e.g. --data.init_args.data_dir data/<task>_64 (the data module
# resizes stored frames to image_size, so 64 px episodes would silently serve a 224 px run).
trainer:
  max_epochs: 3
  log_every_n_steps: 5
  limit_train_batches: 20
  limit_val_batches: 2
  gradient_clip_val: 1.0
model:
  init_args:
    mae:
      init_args:
        image_size: 64
        patch_size: 8
        embed_dim: 64
        depth: 2
        num_heads: 4
        decoder_embed_dim: 64
        decoder_depth: 1
        decoder_num_heads: 4
    lr: 1.0e-3
    warmup_epochs: 0.5
    image_log_every_n_epochs: 1
data:
  init_args:
    image_size: 64
    batch_size: 16
    episodes: 4
    num_workers: 0
    collect_workers: 2
