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

from maeselect.checkpoints import read_mvmae_checkpoint
from maeselect.models.encoders import ResNetEncoder
from maeselect.models.mvmae import MVMAE
from maeselect.models.observation_encoder import ObservationEncoder, TokenLayout
from maeselect.models.per_view_observation import PerViewObservation

__all__ = [
    "OBSERVATIONS", "MAEContext", "MAEEncoderFeatures", "ObservationEncoder", "ResNetObservation",
    "build_observation",
]


def _build_mvmae(
    cameras: list[str], image_size: int, state_dim: int, mae_ckpt: str | None, mvmae: dict | None
):
    """The MV-MAE from a pretraining checkpoint, or freshly initialised from ``mvmae`` options.

    Returns the module and the camera order it was trained with (to map our views onto its ids).
    """
    if mae_ckpt is not None:
        config, state, saved_cameras = read_mvmae_checkpoint(mae_ckpt)
        mae = MVMAE(**config)
        mae.load_state_dict(state)
        mae_cameras = saved_cameras or list(cameras)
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
        freeze: keep phi fixed (the paper fine-tunes it; off by default). The contexts are then
            computed under ``no_grad`` (no backward through the MV-MAE) and there is no L_MAE.
        cache: keep every context computed for a frame key (see :class:`ObservationEncoder`) in RAM
            and reuse it; needs ``freeze`` (a trained phi would make the cache stale).
        mark_visible: add one learned vector (zero at the start) to the tokens of the view(s) that
            were seen, so that the action decoder can tell observed tokens from the MV-MAE's estimate
            of the other views. Off by default (the paper). The MV-MAE's decoder output does not say
            which view was visible, and one policy that serves every camera (MAE-Select) gets either.
            On the tuning task it did not make that policy stronger (BENCHMARKS.md, issue 18).

    ``mae_ids`` maps our camera index to the MV-MAE's view id (its view embeddings follow the camera
    order it was pretrained with). It is saved in the state dict: a policy rebuilt from its checkpoint
    without the pretraining file keeps the order its MV-MAE was trained with.
    """

    def __init__(
        self,
        cameras: list[str],
        image_size: int,
        state_dim: int,
        mae_ckpt: str | None = None,
        mvmae: dict | None = None,
        freeze: bool = False,
        cache: bool = False,
        mark_visible: bool = False,
    ):
        super().__init__()
        if cache and not freeze:
            raise ValueError(
                "model.init_args.context_cache needs model.init_args.freeze_mae: true "
                "(contexts of an MV-MAE that trains change every step)"
            )
        self.mae, mae_cameras = _build_mvmae(cameras, image_size, state_dim, mae_ckpt, mvmae)
        if mark_visible and self.mae.context_readout != "all":
            # mark_visible flags whole view blocks; a view_mean context has none to flag.
            raise ValueError(
                "model.init_args.mark_visible needs the MV-MAE's context_readout: all, not "
                f"{self.mae.context_readout!r}"
            )
        self.mae_cameras = list(mae_cameras)
        self.register_buffer("mae_ids", torch.tensor([mae_cameras.index(c) for c in cameras]))
        self.out_dim = self.mae.context_dim
        self.frozen = bool(freeze)
        if freeze:
            self.mae.requires_grad_(False)
        self.cache: dict[tuple[int, tuple[int, ...]], torch.Tensor] | None = {} if cache else None
        # Trains even with a frozen MV-MAE: it belongs to the policy's reading of C_t, not to phi.
        self.visible_embed = nn.Parameter(torch.zeros(self.out_dim)) if mark_visible else None

    def _mark(self, context: torch.Tensor, view_ids: torch.Tensor) -> torch.Tensor:
        """``context`` (B, V*N_p, D) with ``visible_embed`` added to the tokens of ``view_ids`` (B, n)."""
        if self.visible_embed is None:
            return context
        b, n_tok = context.shape[:2]
        per_view = n_tok // self.mae.num_views
        seen = torch.zeros(b, self.mae.num_views, dtype=context.dtype, device=context.device)
        seen.scatter_(1, self.mae_ids[view_ids], 1.0)
        flags = seen.repeat_interleave(per_view, dim=1)  # view-major tokens: v * N_p + i
        return context + flags[..., None] * self.visible_embed

    def _context(self, views: torch.Tensor, view_ids: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.frozen):
            return self.mae.context(views, self.mae_ids[view_ids], qpos)

    def forward(
        self,
        views: torch.Tensor,
        view_ids: torch.Tensor,
        qpos: torch.Tensor,
        keys: torch.Tensor | None = None,
    ) -> torch.Tensor:
        if self.cache is None or keys is None:
            return self._mark(self._context(views, view_ids, qpos), view_ids)
        wanted = [(int(k), tuple(ids)) for k, ids in zip(keys.tolist(), view_ids.tolist(), strict=True)]
        missing = [i for i, key in enumerate(wanted) if key not in self.cache]
        if missing:
            rows = torch.tensor(missing, device=views.device)
            fresh = self._context(views[rows], view_ids[rows], qpos[rows]).to("cpu")
            for i, ctx in zip(missing, fresh, strict=True):
                self.cache[wanted[i]] = ctx
        return self._mark(torch.stack([self.cache[key] for key in wanted]).to(views.device), view_ids)

    def token_layout(self, fixed_views: list[int] | None) -> TokenLayout:
        """Every MV-MAE view's block (view id = the MV-MAE's), observed where the sample's camera maps."""
        if self.mae.context_readout != "all":
            raise ValueError(
                "memory_embedding needs the MV-MAE's context_readout: all (one block of tokens per view), "
                f"not {self.mae.context_readout!r}"
            )
        ids = self.mae_ids.tolist()
        seen = None if fixed_views is None else tuple(ids[v] for v in fixed_views)
        return TokenLayout(self.mae.num_views, tuple(range(self.mae.num_views)), tuple(ids), seen)

    def cache_bytes(self) -> int:
        """RAM held by the context cache (0 without one)."""
        return sum(t.numel() * t.element_size() for t in (self.cache or {}).values())

    def mae_loss(self, images: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor | None:
        if self.frozen or images.shape[1] != self.mae.num_views:
            # Frozen: nothing to learn from it. A camera subset cannot reconstruct the full view set.
            return None
        # The MV-MAE reconstructs its views in its own order: put our cameras into it.
        return self.mae(images[:, torch.argsort(self.mae_ids)], qpos).loss


class MAEEncoderFeatures(MAEContext):
    """f_phi(o_t^v) only: the encoder tokens of the visible view(s) (B, n*N_p, D_enc); Table 3."""

    def __init__(self, cameras: list[str], image_size: int, state_dim: int, **kwargs):
        super().__init__(cameras, image_size, state_dim, **kwargs)
        self.out_dim = self.mae.encoder_dim

    def forward(
        self,
        views: torch.Tensor,
        view_ids: torch.Tensor,
        qpos: torch.Tensor,
        keys: torch.Tensor | None = None,
    ) -> torch.Tensor:
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.frozen):
            return self.mae.encode(views, self.mae_ids[view_ids])

    def token_layout(self, fixed_views: list[int] | None) -> TokenLayout:
        """The seen views' encoder tokens only, one block each (view id = the MV-MAE's)."""
        return self.seen_views_layout(self.mae.num_views, self.mae_ids.tolist(), fixed_views)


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

    def forward(
        self,
        views: torch.Tensor,
        view_ids: torch.Tensor,
        qpos: torch.Tensor,
        keys: torch.Tensor | None = None,
    ) -> torch.Tensor:
        return self.encoder(views, view_ids)

    def token_layout(self, fixed_views: list[int] | None) -> TokenLayout:
        """The seen views' ResNet tokens only, one block each (view id = the camera index)."""
        n = self.encoder.num_views
        return self.seen_views_layout(n, list(range(n)), fixed_views)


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
    context_cache: bool = False,
    mark_visible: bool = False,
    per_view: bool = False,
) -> ObservationEncoder:
    """The observation encoder ``kind`` (one of :data:`OBSERVATIONS`) with its own options.

    ``per_view``: one copy of the encoder per camera
    (:class:`~maeselect.models.per_view_observation.PerViewObservation`; ``mae_context`` or
    ``resnet``).
    """
    if kind not in OBSERVATIONS:
        raise ValueError(f"model.init_args.observation {kind!r} is not one of {sorted(OBSERVATIONS)}")
    if per_view and kind not in ("mae_context", "resnet"):
        raise ValueError(
            f"model.init_args.phi_per_view is for observation: mae_context or resnet, not {kind}"
        )
    if mark_visible and kind != "mae_context":
        raise ValueError(f"model.init_args.mark_visible is for observation: mae_context, not {kind}")
    if kind == "resnet":
        if context_cache:
            raise ValueError("model.init_args.context_cache is for MV-MAE observations, not resnet")
        encoder = ResNetObservation(cameras, image_size, state_dim, resnet=resnet)
    elif context_cache and kind != "mae_context":
        raise ValueError(f"model.init_args.context_cache is for observation: mae_context, not {kind}")
    elif kind == "mae_context":
        encoder = MAEContext(
            cameras, image_size, state_dim, mae_ckpt=mae_ckpt, mvmae=mvmae, freeze=freeze_mae,
            cache=context_cache, mark_visible=mark_visible,
        )
    else:
        return OBSERVATIONS[kind](
            cameras, image_size, state_dim, mae_ckpt=mae_ckpt, mvmae=mvmae, freeze=freeze_mae
        )
    return PerViewObservation(encoder, cameras) if per_view else encoder
