# MV-MAE pretraining, Put Box In Bin behind a screen (MuJoCo; not one of the paper's tasks), cameras top and left.
# Paper values (Sec. 3.2, 4.3): 224x224 input (crops of the 240x240 frames the joint stage also
# uses), patch 16, width 512, 12-layer encoder, 8-layer decoder, mask 0.9 + one whole view, batch 128,
# 100 epochs, AdamW betas 0.9/0.95, weight decay 0.05, warm-up then cosine.
#   python cli.py fit --config configs/mae/box_in_bin_screen.yaml                          # GPU, paper size
#   python cli.py fit --config configs/mae/box_in_bin_screen.yaml --config configs/mae/cpu.yaml  # CPU, tiny
# The data is generated on the fly (task: box_in_bin_screen) when data_dir holds no episodes.
# The checkpoint the joint stage loads: runs/mae/box_in_bin_screen/last.ckpt (maeselect.pretrain.load_mvmae).
seed_everything: 0
trainer:
  max_epochs: 100
  log_every_n_steps: 10
  check_val_every_n_epoch: 1
  gradient_clip_val: 1.0
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        dirpath: runs/mae/box_in_bin_screen
        filename: "mae-{epoch:03d}"
        monitor: val/loss
        mode: min
        save_top_k: 1
    # last.ckpt (what the joint stage loads) after every epoch: the final MV-MAE, and where
    # --ckpt_path last resumes. save_last above would write it only when val/loss improves.
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        dirpath: runs/mae/box_in_bin_screen
        filename: last
        every_n_epochs: 1
        save_top_k: 1
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args:
        logging_interval: step
model:
  class_path: maeselect.pretrain.MAEPretrainModule
  init_args:
    mae:
      class_path: maeselect.models.mvmae.MVMAE
      init_args:
        num_views: 2
        image_size: 224    # = data crop_size (linked to model.init_args.image_size and checked)
        patch_size: 16
        stem: conv
        embed_dim: 512
        depth: 12
        num_heads: 8
        decoder_embed_dim: 512
        decoder_depth: 8
        decoder_num_heads: 8
        mlp_ratio: 4.0
        mask_ratio: 0.9
        masked_views: 1
        target: pixels     # Eq. 1; see maeselect/models/mvmae.py for why not pixels_norm
        loss_on: all       # Eq. 1 sums over all of O_t (as MV-MWM); see mvmae.py
    lr: 1.5e-4
    weight_decay: 0.05
    betas: [0.9, 0.95]
    warmup_epochs: 5
    min_lr_ratio: 0.0
    qpos_norm: minmax
    image_log_every_n_epochs: 5
    image_log_samples: 4
data:
  class_path: maeselect.data.ChunkDataModule
  init_args:
    data_dir: data/box_in_bin_screen
    task: box_in_bin_screen
    cameras: [top, left]
    chunk_size: 100
    image_size: 240
    crop_size: 224
    batch_size: 128
    num_workers: 4
    pairs: false
    episodes: 50
