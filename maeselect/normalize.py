"""Normalisation of qpos and actions, held inside every model so a checkpoint needs no dataset.

Statistics (``stats.json`` beside the data, computed by ``maeselect.data`` over the training
episodes) have the form ``{"qpos": {"mean", "std", "min", "max"}, "action": {...}}``, one list of
per-dimension floats each. Two modes:

- ``minmax``: maps [min, max] to [-1, 1] (diffusion decoders, whose samples are clipped there);
- ``meanstd``: (x - mean) / std (ACT).

Constant dimensions (max - min or std below ``eps``) are guarded: they map to 0 and back to the
constant, instead of dividing by zero.
"""

from __future__ import annotations

import torch
from torch import nn

MODES = ("minmax", "meanstd")
KEYS = ("qpos", "action")
EPS = 1e-4


class Normalizer(nn.Module):
    """Per-key affine normalisation ``y = (x - offset) / scale`` kept as buffers (so in checkpoints).

    Args:
        stats: the ``stats.json`` dictionary, or ``None`` to create placeholders of the given dims
            (filled later by :meth:`load_stats` or by ``load_state_dict`` from a checkpoint).
        mode: ``"minmax"`` or ``"meanstd"`` for every key, or a dict per key
            (e.g. ``{"qpos": "minmax", "action": "meanstd"}``).
        dims: per-key dimensions, needed only when ``stats`` is ``None``.
    """

    def __init__(
        self,
        stats: dict | None = None,
        mode: str | dict[str, str] = "minmax",
        dims: dict[str, int] | None = None,
    ):
        super().__init__()
        modes = dict(mode) if isinstance(mode, dict) else {key: mode for key in KEYS}
        for key in KEYS:
            if modes.get(key) not in MODES:
                raise ValueError(f"normalisation mode {modes.get(key)!r} of {key!r} is not one of {MODES}")
        self.modes = modes
        self.mode = modes["action"]
        if stats is None and dims is None:
            raise ValueError("Normalizer needs either stats or dims")
        for key in KEYS:
            dim = len(stats[key]["mean"]) if stats is not None else dims[key]
            self.register_buffer(f"{key}_offset", torch.zeros(dim))
            self.register_buffer(f"{key}_scale", torch.ones(dim))
        self.register_buffer("fitted", torch.tensor(False))
        if stats is not None:
            self.load_stats(stats)

    def load_stats(self, stats: dict) -> None:
        """Fill the buffers from a ``stats.json`` dictionary (validated)."""
        for key in KEYS:
            if key not in stats or not all(k in stats[key] for k in ("mean", "std", "min", "max")):
                raise ValueError(
                    f"normalisation stats lack {key!r} with mean/std/min/max; got {sorted(stats)}"
                )
            s = {
                k: torch.as_tensor(stats[key][k], dtype=torch.float32) for k in ("mean", "std", "min", "max")
            }
            if self.modes[key] == "minmax":
                offset = (s["max"] + s["min"]) / 2
                scale = (s["max"] - s["min"]) / 2
            else:
                offset, scale = s["mean"], s["std"]
            constant = scale < EPS
            # A constant dimension carries no information: map it to 0 and back to its value.
            scale = torch.where(constant, torch.ones_like(scale), scale)
            getattr(self, f"{key}_offset").copy_(offset)
            getattr(self, f"{key}_scale").copy_(scale)
        self.fitted.fill_(True)

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        """Map physical values ``x`` (..., D) of ``key`` ("qpos" or "action") to normalised ones."""
        self._check(key)
        return (x - getattr(self, f"{key}_offset")) / getattr(self, f"{key}_scale")

    def unnormalize(self, key: str, y: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalize`."""
        self._check(key)
        return y * getattr(self, f"{key}_scale") + getattr(self, f"{key}_offset")

    def _check(self, key: str) -> None:
        if key not in KEYS:
            raise KeyError(f"unknown normalisation key {key!r}; valid: {KEYS}")
        if not bool(self.fitted):
            raise RuntimeError(
                "normalisation statistics were never loaded: train with a data module that provides "
                "stats.json, or load a checkpoint that carries them"
            )
