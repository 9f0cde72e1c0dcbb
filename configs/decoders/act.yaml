# Swap any experiment's action decoder to act: add --config configs/decoders/act.yaml
model:
  init_args:
    decoder:
      class_path: maeselect.models.decoders.act.ACTDecoder
      init_args: {hidden_dim: 512, heads: 8, encoder_layers: 4, memory_layers: 4, layers: 7, ffn_dim: 3200, dropout: 0.1,
        latent_dim: 32, kl_weight: 10.0}
    normalization: meanstd
    lr: 1.0e-05
    weight_decay: 0.0001
