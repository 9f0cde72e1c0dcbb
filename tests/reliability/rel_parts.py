"""Callbacks and helpers of the reliability tests, importable by class path from ``python cli.py fit``
subprocesses (the tests put this folder on PYTHONPATH)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import lightning as L
import torch


def digest(tensors) -> str:
    """sha256 of the bytes of ``tensors`` (in order): equal digests mean bit-identical weights."""
    h = hashlib.sha256()
    for t in tensors:
        h.update(t.detach().cpu().contiguous().float().numpy().tobytes())
    return h.hexdigest()


class StepLosses(L.Callback):
    """Record, on every rank, each optimiser step's loss, learning rate, epoch and stage; written to
    ``<out>/losses_rank<R>.json`` when the fit ends or fails (a killed run keeps what it logged)."""

    def __init__(self, out: str):
        self.out = Path(out)
        self.steps: list[dict] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        loss = outputs["loss"] if isinstance(outputs, dict) else outputs
        self.steps.append({
            "step": int(trainer.global_step),
            "epoch": int(trainer.current_epoch),
            "loss": float(loss),
            "lr": float(trainer.optimizers[0].param_groups[0]["lr"]),
            "stage": int(getattr(pl_module, "stage", torch.tensor(0))),
        })

    def _write(self, trainer) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / f"losses_rank{trainer.global_rank}.json").write_text(json.dumps(self.steps))

    def on_train_end(self, trainer, pl_module) -> None:
        self._write(trainer)

    def on_exception(self, trainer, pl_module, exception) -> None:
        self._write(trainer)


class RankProbe(L.Callback):
    """At the end of training, write ``<out>/probe_rank<R>.json`` on every rank: the world, the training
    sampler's shard, and digests of each network's weights (DDP must keep them identical on all ranks)."""

    def __init__(self, out: str):
        self.out = Path(out)
        self.batches = 0
        self.samples: list[list[int]] = []
        self.at_start: dict[str, str] = {}

    @staticmethod
    def _digests(pl_module) -> dict[str, str]:
        return {name: digest(module.parameters()) for name, module in pl_module.named_children()
                if any(True for _ in module.parameters())}

    def on_train_start(self, trainer, pl_module) -> None:
        self.at_start = self._digests(pl_module)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.batches += 1
        epoch = trainer.current_epoch
        self.samples += [[epoch, int(e), int(t)] for e, t in zip(batch["episode"], batch["t"], strict=True)]

    def on_train_end(self, trainer, pl_module) -> None:
        loader = trainer.train_dataloader
        sampler = getattr(loader, "sampler", None)
        nets = self._digests(pl_module)
        info = {
            "world_size": trainer.world_size,
            "global_rank": trainer.global_rank,
            "batches": self.batches,
            "samples": self.samples,
            "sampler": type(sampler).__name__,
            "num_replicas": getattr(sampler, "num_replicas", None),
            "rank_of_sampler": getattr(sampler, "rank", None),
            "digests": nets,
            "digests_at_start": self.at_start,
            "stage": int(getattr(pl_module, "stage", torch.tensor(0))),
        }
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / f"probe_rank{trainer.global_rank}.json").write_text(json.dumps(info, indent=1))


# -- tiny parts ------------------------------------------------------------------------------------
FRAME, CROP, CHUNK = 40, 32, 20
CAMERAS = ["top", "left"]
TINY_MAE = dict(patch_size=8, embed_dim=32, depth=1, num_heads=2, decoder_embed_dim=32, decoder_depth=1,
                decoder_num_heads=2, mask_ratio=0.75, masked_views=1)


def tiny_policy_module(decoder: str = "diffusion", select: bool = True, **kw):
    """A tiny MAE-Select (or fixed-view) PolicyModule for box_in_bin at 32 px; ``kw`` overrides."""
    import functools

    from maeselect.models.decoders.act import ACTDecoder
    from maeselect.models.decoders.diffusion import DiffusionDecoder
    from maeselect.models.selector import ViewSelector
    from maeselect.policy_module import PolicyModule

    decoders = {
        # dropout on: resume must also restore the RNG that dropout draws from
        "diffusion": functools.partial(DiffusionDecoder, hidden_dim=32, layers=1, heads=2, dropout=0.1,
                                       num_inference_steps=2),
        "act": functools.partial(ACTDecoder, hidden_dim=32, heads=2, encoder_layers=1, memory_layers=1,
                                 layers=1, ffn_dim=64, dropout=0.1),
    }
    options = dict(
        decoder=decoders[decoder], observation="mae_context", mvmae=TINY_MAE,
        selector=functools.partial(ViewSelector, hidden=32, depth=1, heads=2) if select else None,
        cameras=CAMERAS, chunk_size=CHUNK, image_size=CROP, frame_size=FRAME, task="box_in_bin",
        state_dim=7, action_dim=7, warmup_steps=2, lr=1e-3,
        normalization="minmax" if decoder == "diffusion" else "meanstd",
    )
    options.update(kw)
    return PolicyModule(**options)


def datamodule(data_dir, **kw):
    from maeselect.data import ChunkDataModule

    options = dict(cameras=CAMERAS, chunk_size=CHUNK, image_size=FRAME, crop_size=CROP, batch_size=8,
                   num_workers=0, val_fraction=0.34, pairs=True, task="box_in_bin")
    options.update(kw)
    return ChunkDataModule(str(data_dir), **options)


def trainer(root, epochs: int, callbacks=(), **kw) -> L.Trainer:
    options = dict(max_epochs=epochs, limit_train_batches=3, limit_val_batches=1, logger=False,
                   enable_progress_bar=False, enable_model_summary=False, default_root_dir=str(root),
                   num_sanity_val_steps=0, accelerator="cpu", devices=1)
    options.update(kw)
    return L.Trainer(callbacks=list(callbacks), **options)
