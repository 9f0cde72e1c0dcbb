# bench/gpu.sh --tiny: the medium run's every path (bf16 mixed precision, DataLoader workers, the
# reproduce.py rows and their evaluation) at a toy size on the CPU, for tests/bench/test_gpu_sh.py.
episodes: 2
collect_image_size: 40
jobs: 1
policy:
  trainer: {max_epochs: 1, limit_train_batches: 2, limit_val_batches: 1, accelerator: cpu, devices: 1,
    precision: bf16-mixed}
  model: {init_args: {state_dropout: 0.5}}
  data:
    init_args: {image_size: 40, crop_size: 32, random_crop: false, chunk_size: 20, batch_size: 4, num_workers: 1}
resnet:
  diffusion: {out_dim: 16, spatial: tokens, stages: 2}
  act: {out_dim: 16, spatial: tokens, stages: 2}
diffusion: {prediction_type: sample, dropout: 0.0}
mae:
  trainer: {max_epochs: 1, limit_train_batches: 2, limit_val_batches: 1, accelerator: cpu, devices: 1,
    precision: bf16-mixed}
  model: {init_args: {mae: {init_args: {image_size: 32}}}}
  data: {init_args: {image_size: 40, crop_size: 32, batch_size: 4, num_workers: 1}}
selector: {hidden: 16, heads: 2, depth: 1}
eval: {episodes: 1, seed: 100000, device: cpu}
