# The fixed CPU size of bench/reproduce.py (issue 7). Chosen on the baselines (Diffusion Policy,
# then MAE-Diffusion) on box_in_bin before any MAE-Select run; see BENCHMARKS.md for the probes.
# Every policy row gets configs/<task>_<method>.yaml + configs/cpu.yaml + `policy` below; the MV-MAE
# of stage 0 gets configs/mae/<task>.yaml + configs/mae/cpu.yaml + `mae` below.
episodes: 50              # demonstrations, seeds 0..49 (the paper's 50)
collect_image_size: 72    # frames stored at the training image size (no resize)
jobs: 2                   # rows trained side by side, with 1 thread each on 2 cores
policy:
  trainer: {max_epochs: 6, limit_train_batches: null, limit_val_batches: 2}
  model:
    init_args:
      # ResNet-18 cut after its second stage: an 8 x 8 map at 64 px, where keypoints keep position
      resnet: {out_dim: 64, spatial: softmax, num_keypoints: 32, stages: 2}
  data:
    init_args: {image_size: 72, crop_size: 64, chunk_size: 20, batch_size: 32, num_workers: 0}
mae:
  trainer: {max_epochs: 4, limit_train_batches: null, limit_val_batches: 4}
  data:
    init_args: {image_size: 72, crop_size: 64, batch_size: 32, num_workers: 0}
selector: {hidden: 64, heads: 4, depth: 2}   # the selector at the CPU MV-MAE's width
eval: {episodes: 50, seed: 100000}
