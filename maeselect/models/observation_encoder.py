"""The observation encoder interface: views and s_t in, the context tokens C_t out.

Its own file, below both :mod:`maeselect.models.observation` (the encoders and the factory that
builds them) and :mod:`maeselect.models.per_view_observation` (a copy per camera), so that neither
needs to import the other's module to subclass it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class TokenLayout:
    """Where each token of C_t comes from: equal view blocks, view-major (token j of block b).

    Attributes:
        num_views: how many view ids there are (the size of the view embedding).
        blocks: the view id of each block of C_t, in order; None when C_t holds the seen views only,
            one block a seen view: the view id of block i is then the sample's camera (``view``).
        camera_ids: the view id of each of the policy's cameras (``view`` (B,) indexes it).
        seen: the view ids seen when the decoder is told no camera (a fixed-view baseline that sees
            several at once); None when every sample names its camera.
    """

    num_views: int
    blocks: tuple[int, ...] | None
    camera_ids: tuple[int, ...]
    seen: tuple[int, ...] | None = None

    def __post_init__(self):
        ids = list(self.blocks or ()) + list(self.camera_ids) + list(self.seen or ())
        if self.num_views < 1 or any(not 0 <= i < self.num_views for i in ids):
            raise ValueError(f"TokenLayout: view ids must be in [0, {self.num_views}); got {self}")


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

    def token_layout(self, fixed_views: list[int] | None) -> TokenLayout:
        """Where each token of this encoder's C_t comes from (read by a decoder's memory embedding).

        ``fixed_views``: the camera indices a fixed-view baseline sees at every step, in order; None
        when each sample is seen from one camera it names (MAE-Select).
        """
        raise NotImplementedError(f"{type(self).__name__} does not describe its tokens' layout")

    @staticmethod
    def seen_views_layout(
        num_views: int, camera_ids: list[int], fixed_views: list[int] | None
    ) -> TokenLayout:
        """The layout of a C_t that holds only the seen views' tokens, one block a view, with
        ``camera_ids`` the view id of each policy camera."""
        fixed = None if fixed_views is None else tuple(camera_ids[v] for v in fixed_views)
        return TokenLayout(num_views, fixed, tuple(camera_ids), fixed)
