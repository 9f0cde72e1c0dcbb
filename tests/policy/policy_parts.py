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


BIN_SIZE = 32
"""Frame size of the tiny box_in_bin runs below."""


def collect_bin(out, episodes: int = 3):
    """Collect ``episodes`` real box_in_bin demonstrations (top and left, 32 px) into ``out``."""
    from maeselect.sim.collect import collect

    collect(
        "box_in_bin",
        out,
        episodes=episodes,
        cameras=CAMERAS,
        image_size=BIN_SIZE,
        seed=0,
        workers=1,
        progress=False,
    )
    return out


def bin_data_args(data_dir, pairs: bool = True, chunk: int = 20) -> dict:
    """ChunkDataModule options for the demonstrations of :func:`collect_bin`."""
    return dict(
        data_dir=str(data_dir),
        cameras=CAMERAS,
        chunk_size=chunk,
        image_size=BIN_SIZE,
        batch_size=8,
        num_workers=0,
        val_fraction=0.34,
        pairs=pairs,
        task="box_in_bin",
    )


def bin_datamodule(data_dir, pairs: bool = True, chunk: int = 20):
    from maeselect.data import ChunkDataModule

    return ChunkDataModule(**bin_data_args(data_dir, pairs, chunk))


def bin_module(**kw) -> PolicyModule:
    """A tiny MAE-Select (MV-MAE, diffusion, selector) for the demonstrations of :func:`collect_bin`;
    ``kw`` overrides any option (``selector=None, views=[...]`` for a fixed-view policy)."""
    options = dict(
        decoder=functools.partial(
            DiffusionDecoder, hidden_dim=32, layers=1, heads=2, dropout=0.0, num_inference_steps=3
        ),
        observation="mae_context",
        mvmae=TINY_MAE,
        selector=functools.partial(ViewSelector, hidden=32, depth=1, heads=2),
        cameras=CAMERAS,
        chunk_size=20,
        image_size=BIN_SIZE,
        frame_size=BIN_SIZE,
        task="box_in_bin",
        state_dim=7,
        action_dim=7,
        warmup_steps=2,
    )
    return PolicyModule(**{**options, **kw})


def tiny_trainer(root, epochs: int, callbacks=(), **kw):
    """A real Lightning trainer for two batches an epoch, no logger or bars."""
    import lightning as L

    return L.Trainer(
        max_epochs=epochs,
        limit_train_batches=2,
        limit_val_batches=1,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=root,
        callbacks=list(callbacks),
        num_sanity_val_steps=0,
        **kw,
    )


def fit_tiny(module: PolicyModule, datamodule, root, epochs: int = 1):
    """Fit ``module`` with :func:`tiny_trainer` and save it in a run's layout,
    ``<root>/runs/tiny/version_0/checkpoints/last.ckpt`` (what the bench scripts name their results
    after); returns that path."""
    from pathlib import Path

    import lightning as L

    L.seed_everything(0)
    trainer = tiny_trainer(root, epochs)
    trainer.fit(module, datamodule)
    path = Path(root) / "runs" / "tiny" / "version_0" / "checkpoints" / "last.ckpt"
    path.parent.mkdir(parents=True)
    trainer.save_checkpoint(path)
    return path
