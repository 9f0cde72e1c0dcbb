"""Tiny policy modules and chunk-pair batches for the joint-training tests (imported by name)."""

from __future__ import annotations

import functools

import torch

from maeselect.models.decoders.act import ACTDecoder
from maeselect.models.decoders.diffusion import DiffusionDecoder
from maeselect.models.selector import ViewSelector
from maeselect.policy_module import PolicyModule

CAMERAS = ["top", "left"]
S, A, T, H = 5, 4, 6, 32
TINY_MAE = dict(
    patch_size=8,
    embed_dim=32,
    depth=1,
    num_heads=2,
    decoder_embed_dim=32,
    decoder_depth=1,
    decoder_num_heads=2,
    mask_ratio=0.75,
    masked_views=1,
)
DECODERS = {
    "diffusion": functools.partial(DiffusionDecoder, hidden_dim=32, layers=1, heads=2, dropout=0.0),
    "act": functools.partial(
        ACTDecoder,
        hidden_dim=32,
        heads=2,
        encoder_layers=1,
        memory_layers=1,
        layers=2,
        ffn_dim=64,
        dropout=0.0,
    ),
}
STATS = {
    k: {"mean": [0.0] * d, "std": [1.0] * d, "min": [-1.0] * d, "max": [1.0] * d}
    for k, d in (("qpos", S), ("action", A))
}


def make_module(decoder: str = "diffusion", select: bool = True, observation: str = "mae_context", **kw):
    selector = functools.partial(ViewSelector, hidden=32, depth=1, heads=2) if select else None
    module = PolicyModule(
        decoder=DECODERS[decoder],
        observation=observation,
        mvmae=kw.pop("mvmae", TINY_MAE),
        resnet={"out_dim": 32},
        selector=selector,
        cameras=CAMERAS,
        chunk_size=T,
        image_size=H,
        frame_size=H,
        state_dim=S,
        action_dim=A,
        normalization="minmax" if decoder == "diffusion" else "meanstd",
        **kw,
    )
    module.normalizer.load_stats(STATS)
    return module


def make_batch(b: int = 4, seed: int = 0, pairs: bool = True) -> dict:
    g = torch.Generator().manual_seed(seed)
    batch = {
        "images": torch.randint(0, 256, (b, len(CAMERAS), 3, H, H), generator=g, dtype=torch.uint8),
        "qpos": torch.rand(b, S, generator=g) * 2 - 1,
        "actions": torch.rand(b, T, A, generator=g) * 2 - 1,
        "is_pad": torch.zeros(b, T, dtype=torch.bool),
        "episode": torch.arange(b),
        "t": torch.zeros(b, dtype=torch.long),
    }
    if pairs:
        batch.update(
            next_images=torch.randint(0, 256, (b, len(CAMERAS), 3, H, H), generator=g, dtype=torch.uint8),
            next_qpos=torch.rand(b, S, generator=g) * 2 - 1,
            next_actions=torch.rand(b, T, A, generator=g) * 2 - 1,
            next_is_pad=torch.zeros(b, T, dtype=torch.bool),
        )
    return batch
