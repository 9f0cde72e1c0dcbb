# The demo's committed policy, each camera's Diffusion Policy (laid over configs/box_in_cabinet_dp.yaml
# + configs/cpu.yaml): bench/repro_cpu_16ep.yaml's size for box_in_cabinet, the plateau budget of the
# benchmark, where Diffusion Policy left placed 41/50 in each of two trainings
# (bench/results/epochs16*/repro_box_in_cabinet.json). Chunk 20, batch 32, no random crop, qpos hidden
# from half the training samples, the ResNet-18 cut after its second stage (feature-map tokens), the
# diffusion decoder predicting the clean chunk without dropout.
trainer: {max_epochs: 16, limit_train_batches: null, limit_val_batches: 4, enable_progress_bar: false}
model:
  init_args:
    state_dropout: 0.5
    resnet: {out_dim: 64, spatial: tokens, stages: 2}
    decoder:
      init_args: {prediction_type: sample, dropout: 0.0}
data:
  init_args: {image_size: 72, crop_size: 64, random_crop: false, chunk_size: 20, batch_size: 32, num_workers: 0,
    episodes: 50}
