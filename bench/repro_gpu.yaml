# The medium size of bench/gpu.sh (issue 19): on one GPU, MAE-Select against each fixed camera on one
# task (box_in_bin), collected, pretrained, trained and evaluated in about 4 minutes, in bf16 mixed
# precision with DataLoader workers (pinned memory). Read by `bench/reproduce.py --size` like
# bench/repro_cpu.yaml; the three rows train side by side on the one GPU (`jobs`). Not yet timed on a
# GPU: if a row does not finish within gpu.sh's limit, lower `limit_train_batches` first.
episodes: 30              # demonstrations, seeds 0..29
collect_image_size: 104   # frames stored at the training image size (no resize)
jobs: 3                   # rows trained side by side on the one GPU, cpu_count / 3 threads each
policy:
  trainer: {max_epochs: 10, limit_train_batches: 60, limit_val_batches: 2, accelerator: gpu, devices: 1,
    precision: bf16-mixed}
  model: {init_args: {state_dropout: 0.5}}
  data:
    init_args: {image_size: 104, crop_size: 96, random_crop: false, chunk_size: 20, batch_size: 64, num_workers: 4}
resnet:
  diffusion: {out_dim: 128, spatial: tokens, stages: 2}
  act: {out_dim: 128, spatial: tokens, stages: 2}
diffusion: {prediction_type: sample, dropout: 0.0, hidden_dim: 256, heads: 8, ffn_dim: 1024, layers: 4}
mae:
  trainer: {max_epochs: 8, limit_train_batches: 60, limit_val_batches: 2, accelerator: gpu, devices: 1,
    precision: bf16-mixed}
  model:
    init_args:
      mae:
        init_args: {image_size: 96, patch_size: 8, embed_dim: 256, depth: 4, num_heads: 8, decoder_embed_dim: 256,
          decoder_depth: 2, decoder_num_heads: 8}
  data:
    init_args: {image_size: 104, crop_size: 96, batch_size: 64, num_workers: 4}
selector: {hidden: 128, heads: 4, depth: 2}
eval: {episodes: 50, seed: 100000, device: cuda}
