"""Observation encoders: what turns the visible view(s) and s_t into the context tokens C_t.

Every encoder maps ``views`` (B, n, 3, H, W) float in [0, 1] with ``view_ids`` (B, n) (indices into
the camera set) and normalised ``qpos`` (B, S) to tokens (B, N, D), read by the action decoder and
the viewpoint selector. The three are the paper's three ways of seeing:

- :class:`MAEContext`: C_t = g_phi(f_phi(o_t^v), s_t), the full MV-MAE (MAE-Diffusion, MAE-ACT,
  MAE-Select): the decoder's estimate of every view from the visible one(s).
- :class:`MAEEncoderFeatures`: f_phi only (the MAE-Encoder ablation of Table 3).
- :class:`ResNetObservation`: a ResNet-18 per view (Diffusion Policy and ACT baselines).

The policy module builds one with :func:`build_observation` from a flat configuration
(``observation: mae_context | mae_encoder | resnet``, ``mae_ckpt``, ``mvmae``, ``resnet``), so one
CPU overlay can shrink every method's encoder without knowing which one a config uses.
"""

from __future__ import annotations

import inspect
import warnings

import torch
from torch import nn

from maeselect.checkpoints import CHECKPOINT_KEY, load_mvmae
from maeselect.models.encoders import ResNetEncoder
from maeselect.models.mvmae import MVMAE


class ObservationEncoder(nn.Module):
    """Base: ``forward(views, view_ids, qpos) -> (B, N, out_dim)``; ``mae_loss`` when it has one."""

    out_dim: int

    def forward(self, views: torch.Tensor, view_ids: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def mae_loss(self, images: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor | None:
        """L_MAE of Eq. 1 on all views ``images`` (B, V, 3, H, W); None for encoders without one."""
        return None


def _build_mvmae(
    cameras: list[str], image_size: int, state_dim: int, mae_ckpt: str | None, mvmae: dict | None
):
    """The MV-MAE from a pretraining checkpoint, or freshly initialised from ``mvmae`` options.

    Returns the module and the camera order it was trained with (to map our views onto its ids).
    """
    if mae_ckpt is not None:
        mae = load_mvmae(mae_ckpt)
        meta = torch.load(mae_ckpt, map_location="cpu", weights_only=False).get(CHECKPOINT_KEY, {})
        mae_cameras = meta.get("cameras") or list(cameras)
        missing = [c for c in cameras if c not in mae_cameras]
        if missing:
            raise ValueError(
                f"MV-MAE checkpoint {mae_ckpt} was pretrained on cameras {mae_cameras}; "
                f"the policy's cameras {missing} are not among them"
            )
        if mae.image_size != image_size:
            raise ValueError(
                f"MV-MAE checkpoint {mae_ckpt} expects {mae.image_size}px images; "
                f"the policy sees {image_size}px "
                "(set data.image_size / data.crop_size to match)"
            )
        return mae, list(mae_cameras)
    options = dict(mvmae or {})
    valid = set(inspect.signature(MVMAE.__init__).parameters) - {"self", "image_size", "state_dim"}
    bad = sorted(set(options) - valid)
    if bad:
        raise ValueError(
            f"unknown MV-MAE option(s) {bad} under model.init_args.mvmae; valid: {sorted(valid)}"
        )
    warnings.warn(
        "MV-MAE is freshly initialised (model.init_args.mae_ckpt is null): fine for smoke tests, but the "
        "paper's method starts from a pretrained checkpoint "
        "(python cli.py fit --config configs/mae/<task>.yaml)",
        stacklevel=3,
    )
    # num_views may exceed our cameras when a policy on a camera subset is rebuilt from its checkpoint.
    options.setdefault("num_views", len(cameras))
    return MVMAE(image_size=image_size, state_dim=state_dim, **options), list(cameras)


class MAEContext(ObservationEncoder):
    """C_t = g_phi(f_phi(o_t^v), s_t): the MV-MAE decoder's estimate of all views (B, V*N_p, D).

    Args:
        cameras, image_size, state_dim: supplied by the policy module.
        mae_ckpt: path of a pretraining checkpoint (``configs/mae/<task>.yaml``); null builds a fresh
            MV-MAE from ``mvmae`` (smoke tests and the CPU overlay only).
        mvmae: MVMAE keyword options when ``mae_ckpt`` is null.
        freeze: keep phi fixed (the paper fine-tunes it; off by default).
    """

    def __init__(
        self,
        cameras: list[str],
        image_size: int,
        state_dim: int,
        mae_ckpt: str | None = None,
        mvmae: dict | None = None,
        freeze: bool = False,
    ):
        super().__init__()
        self.mae, mae_cameras = _build_mvmae(cameras, image_size, state_dim, mae_ckpt, mvmae)
        # Our view index -> the MV-MAE's view id (its view embeddings follow its own camera order).
        self.register_buffer(
            "mae_ids", torch.tensor([mae_cameras.index(c) for c in cameras]), persistent=False
        )
        self.out_dim = self.mae.context_dim
        if freeze:
            self.mae.requires_grad_(False)

    def forward(self, views: torch.Tensor, view_ids: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        return self.mae.context(views, self.mae_ids[view_ids], qpos)

    def mae_loss(self, images: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        if images.shape[1] != self.mae.num_views:
            # A policy on a camera subset cannot reconstruct the MV-MAE's full view set.
            return None
        return self.mae(images, qpos).loss


class MAEEncoderFeatures(MAEContext):
    """f_phi(o_t^v) only: the encoder tokens of the visible view(s) (B, n*N_p, D_enc); Table 3."""

    def __init__(self, cameras: list[str], image_size: int, state_dim: int, **kwargs):
        super().__init__(cameras, image_size, state_dim, **kwargs)
        self.out_dim = self.mae.encoder_dim

    def forward(self, views: torch.Tensor, view_ids: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        return self.mae.encode(views, self.mae_ids[view_ids])


class ResNetObservation(ObservationEncoder):
    """A GroupNorm ResNet-18 shared across views (Diffusion Policy / ACT baselines); no L_MAE."""

    def __init__(self, cameras: list[str], image_size: int, state_dim: int, resnet: dict | None = None):
        super().__init__()
        options = dict(resnet or {})
        valid = set(inspect.signature(ResNetEncoder.__init__).parameters) - {"self", "num_views"}
        bad = sorted(set(options) - valid)
        if bad:
            raise ValueError(
                f"unknown ResNet option(s) {bad} under model.init_args.resnet; valid: {sorted(valid)}"
            )
        self.encoder = ResNetEncoder(num_views=len(cameras), **options)
        self.out_dim = self.encoder.out_dim

    def forward(self, views: torch.Tensor, view_ids: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        return self.encoder(views, view_ids)


OBSERVATIONS: dict[str, type[ObservationEncoder]] = {
    "mae_context": MAEContext,
    "mae_encoder": MAEEncoderFeatures,
    "resnet": ResNetObservation,
}


def build_observation(
    kind: str,
    cameras: list[str],
    image_size: int,
    state_dim: int,
    mae_ckpt: str | None = None,
    mvmae: dict | None = None,
    resnet: dict | None = None,
    freeze_mae: bool = False,
) -> ObservationEncoder:
    """The observation encoder ``kind`` (one of :data:`OBSERVATIONS`) with its own options."""
    if kind not in OBSERVATIONS:
        raise ValueError(f"model.init_args.observation {kind!r} is not one of {sorted(OBSERVATIONS)}")
    if kind == "resnet":
        return ResNetObservation(cameras, image_size, state_dim, resnet=resnet)
    return OBSERVATIONS[kind](
        cameras, image_size, state_dim, mae_ckpt=mae_ckpt, mvmae=mvmae, freeze=freeze_mae
    )
