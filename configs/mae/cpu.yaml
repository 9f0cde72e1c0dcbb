# CPU-size overlay for any configs/mae/<task>.yaml: a tiny MV-MAE that trains in a minute or two on
# 2 cores once the episodes exist (72 px frames cropped to 64 as configs/cpu.yaml, patch 8, width 64,
# 2-layer encoder, 1-layer decoder, mask 0.75 + one view, 6 episodes, 5 epochs of at most 30 steps).
#   python cli.py fit --config configs/mae/box_in_bin.yaml --config configs/mae/cpu.yaml
# The checkpoint (runs/mae/<task>/last.ckpt) is then CPU-size: a joint CPU run can load it with
# --model.init_args.mae_ckpt runs/mae/<task>/last.ckpt. Episodes are rendered at 72 px into the task's
# data_dir when it is empty; the data module resizes stored frames to image_size, so keep CPU-size and
# paper-size data apart (--data.init_args.data_dir data/<task>_cpu) if you run both.
trainer:
  max_epochs: 5
  log_every_n_steps: 5
  limit_train_batches: 30
  limit_val_batches: 2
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
        mask_ratio: 0.75   # as configs/cpu.yaml: 16 of 64 patches visible in one view
    lr: 2.0e-3
    warmup_epochs: 0.5
    image_log_every_n_epochs: 1
data:
  init_args:
    image_size: 72
    crop_size: 64
    batch_size: 16
    episodes: 6
    num_workers: 0
    collect_workers: 2
