# Swap any experiment's action decoder to diffusion: add --config configs/decoders/diffusion.yaml
model:
  init_args:
    decoder:
      class_path: maeselect.models.decoders.diffusion.DiffusionDecoder
      init_args: {hidden_dim: 256, layers: 8, heads: 4, dropout: 0.1, num_train_steps: 100, num_inference_steps: 10}
    normalization: minmax
    lr: 0.0001
    weight_decay: 1.0e-06
