"""The observation encoder interface: views and s_t in, the context tokens C_t out.

Its own file, below both :mod:`maeselect.models.observation` (the encoders and the factory that
builds them) and :mod:`maeselect.models.per_view_observation` (a copy per camera), so that neither
needs to import the other's module to subclass it.
"""

from __future__ import annotations

import torch
from torch import nn


class ObservationEncoder(nn.Module):
    """Base: ``forward(views, view_ids, qpos) -> (B, N, out_dim)``; ``mae_loss`` when it has one.

    ``views`` (B, n, 3, H, W) float in [0, 1], ``view_ids`` (B, n) indices into the policy's cameras,
    ``qpos`` (B, S) normalised. ``keys`` (B,) int64, optional: one id per sample of the frame the
    views come from (episode, time and whether qpos was hidden), so that an encoder with a context
    cache can reuse what it computed for that frame; every other encoder ignores it.
    """

    out_dim: int
    frozen: bool = False
    """True when the image encoder does not train: its contexts are computed without gradient, and
    there is no backward through it (a ``mark_visible`` vector added afterwards still trains)."""

    def forward(
        self,
        views: torch.Tensor,
        view_ids: torch.Tensor,
        qpos: torch.Tensor,
        keys: torch.Tensor | None = None,
    ) -> torch.Tensor:
        raise NotImplementedError

    def mae_loss(self, images: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor | None:
        """L_MAE of Eq. 1 on all views ``images`` (B, V, 3, H, W); None for encoders without one."""
        return None
