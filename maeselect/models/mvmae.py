"""The multi-view masked autoencoder (MV-MAE) of MAE-Select, paper Sec. 3.2, Eq. 1.

Data flow (``B`` batch, ``V`` views, ``N_p`` patches per view, ``D`` encoder width, ``D_d`` decoder width):

1. A convolutional stem shared across views turns each view (3, H, W) into a grid of feature patches
   (:mod:`maeselect.models.stem`; ``patch_size`` is the stem's total stride), projected to ``D``.
   Each token gets a learned 1D view embedding and a fixed 2D sin-cos position embedding
   (:mod:`maeselect.models.pos_embed`).
2. Dual masking (:meth:`MVMAE.sample_mask`): ``masked_views`` whole views are removed at random per
   sample (never all: at most V - 1, none when V = 1), then in every remaining view a per-sample random
   permutation keeps the first ``floor(N_p * (1 - mask_ratio))`` patches (at least one). Every sample
   keeps the same number of tokens, so no padding is needed. Removed views never enter the stem.
3. The ViT encoder f_phi (timm ``Block``s) runs on the visible tokens only.
4. The ViT decoder g_phi gets the encoder tokens (projected to ``D_d``) scattered back to their places,
   a shared mask token in every other place of every view, decoder view and position embeddings, and
   one extra token: a linear embedding of the joint state s_t (normalised qpos). It predicts every
   patch of every view.

``context(views, view_ids, qpos)`` is C_t of Algorithm 1: the given view(s) unmasked, every other view
all mask tokens, and the decoder's final hidden states for all ``V * N_p`` patch tokens returned.
``encode`` is the encoder-only variant (the MAE-Encoder ablation, Table 3).

How C_t is read out (``context_readout``; issue 45, beyond the paper):

- ``"all"`` (the paper, the default): every token of every view, ``(B, V * N_p, D_d)``.
- ``"view_mean"``: per patch position the mean over the V view blocks, ``(B, N_p, D_d)``. If the
  decoder's estimate of an unseen view matched that view's own encoding, this readout would be the same
  whichever camera was seen; no token says which camera's block it came from. It is a readout only
  (the same weights, the same pretraining), so it can be measured on any checkpoint
  (``bench/view_invariance.py``).

``cross_view_distance(images, qpos)`` is the relative distance between the contexts of one frame seen
from each single camera, the quantity the paper assumes small; ``maeselect.pretrain`` can add it to
Eq. 1 as a cross-view consistency term (``consistency_weight``, default 0: not in the paper).

Reconstruction target and loss (``target``, ``loss_on``) and the choice made in ``configs/mae/``:

- ``target="pixels"`` (Eq. 1: the images themselves, in [0, 1]), ``"pixels_norm"`` (each patch
  normalised by its own mean and variance, as in MAE) or ``"features"`` (the stem's own feature grid,
  detached; it can collapse, since the stem may learn features that are trivial to predict, so use it
  only for experiments).
- ``loss_on="masked"`` (MAE: removed patches only) or ``"all"`` (every patch of every view).

Our configs use ``target: pixels`` and ``loss_on: all``. ``all`` is Eq. 1 as written (the norm runs over
the whole O_t) and what MV-MWM does; it also trains the decoder states of *visible* patches to keep
their own content, and those states are part of C_t, which the policy reads with the selected view fully
visible. With 90% patch masking plus one of two views removed, about 95% of the loss still falls on
removed patches, so the extra term costs little learning signal. Plain pixels rather than ``pixels_norm``
because simulator frames have large flat regions whose per-patch variance is near zero: normalising them
amplifies quantisation noise into the target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from timm.models.vision_transformer import Block
from torch import nn

from maeselect.models.pos_embed import sincos_2d
from maeselect.models.stem import STEMS, build_stem

TARGETS = ("pixels", "pixels_norm", "features")
LOSS_ON = ("masked", "all")
READOUTS = ("all", "view_mean")
"""Choices of ``context_readout`` (module docstring)."""
CONSISTENCY_TARGETS = ("seen", "both", "seen_ratio")
"""Choices of :meth:`MVMAE.cross_view_distance`'s ``target``."""


def relative_distance(a: torch.Tensor, b: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """``|a - b| / mean(|a|, |b|)`` per sample, norms over every dim but the first.

    a, b (B, ...) -> (B,). Relative, so a model cannot shrink it by scaling its states down; 0 for
    identical inputs, at most 2.
    """
    a, b = a.flatten(1).float(), b.flatten(1).float()
    return (a - b).norm(dim=1) / (0.5 * (a.norm(dim=1) + b.norm(dim=1)) + eps)


@dataclass
class MAEOutput:
    """Result of :meth:`MVMAE.forward`.

    - ``loss``: scalar reconstruction loss (Eq. 1) over the patches ``loss_on`` selects.
    - ``pred``: (B, V, N_p, patch_dim) predicted target of every patch of every view.
    - ``target``: (B, V, N_p, patch_dim) the target (detached).
    - ``mask``: (B, V, N_p) bool, True where the patch was removed from the encoder's input.
    - ``view_mask``: (B, V) bool, True where the whole view was removed.
    """

    loss: torch.Tensor
    pred: torch.Tensor
    target: torch.Tensor
    mask: torch.Tensor
    view_mask: torch.Tensor


def _blocks(dim: int, depth: int, heads: int, mlp_ratio: float) -> nn.ModuleList:
    return nn.ModuleList(
        Block(dim, heads, mlp_ratio=mlp_ratio, qkv_bias=True, norm_layer=nn.LayerNorm) for _ in range(depth)
    )


class MVMAE(nn.Module):
    """Multi-view masked autoencoder: conv stem, dual masking, ViT encoder f_phi and decoder g_phi.

    Args:
        num_views: V, the number of camera views (>= 1), in the data module's camera order.
        image_size: side of the square input images; must be divisible by ``patch_size``.
        patch_size: side of a patch in pixels = the stem's total stride.
        stem: ``"conv"`` (small strided conv stem, as MV-MWM) or ``"resnet"`` (ResNet-18 stages).
        embed_dim, depth, num_heads: the encoder's width, layers and heads.
        decoder_embed_dim, decoder_depth, decoder_num_heads: the decoder's.
        mlp_ratio: hidden width of each block's MLP relative to its width.
        state_dim: dimension of the joint state s_t fed to the decoder.
        mask_ratio: fraction of patches removed from every view that is not removed whole.
        masked_views: views removed whole per sample (clamped to V - 1, so never all views).
        target: ``"pixels"``, ``"pixels_norm"`` or ``"features"`` (module docstring).
        loss_on: ``"masked"`` or ``"all"`` patches (module docstring).
        context_readout: ``"all"`` (the paper) or ``"view_mean"`` tokens of :meth:`context` (module
            docstring); checkpoints written before this option read ``"all"``.
    """

    def __init__(
        self,
        num_views: int,
        image_size: int = 224,
        patch_size: int = 16,
        stem: str = "conv",
        embed_dim: int = 512,
        depth: int = 12,
        num_heads: int = 8,
        decoder_embed_dim: int = 512,
        decoder_depth: int = 8,
        decoder_num_heads: int = 8,
        mlp_ratio: float = 4.0,
        state_dim: int = 14,
        mask_ratio: float = 0.9,
        masked_views: int = 1,
        target: str = "pixels",
        loss_on: str = "masked",
        context_readout: str = "all",
    ):
        super().__init__()
        self.config = dict(
            num_views=num_views, image_size=image_size, patch_size=patch_size, stem=stem,
            embed_dim=embed_dim, depth=depth, num_heads=num_heads, decoder_embed_dim=decoder_embed_dim,
            decoder_depth=decoder_depth, decoder_num_heads=decoder_num_heads, mlp_ratio=mlp_ratio,
            state_dim=state_dim, mask_ratio=mask_ratio, masked_views=masked_views, target=target,
            loss_on=loss_on, context_readout=context_readout,
        )  # fmt: skip
        """Constructor arguments, so a checkpoint can rebuild it (``models.pretrained.load_mvmae``)."""
        self._validate()
        self.num_views = num_views
        self.image_size = image_size
        self.patch_size = patch_size
        self.grid_size = image_size // patch_size
        self.num_patches = self.grid_size**2
        """N_p, patches per view."""
        self.mask_ratio = mask_ratio
        self.masked_views = min(masked_views, num_views - 1)
        """Views removed whole per sample in :meth:`forward` (``masked_views`` clamped to V - 1)."""
        self.keep_per_view = max(1, math.floor(self.num_patches * (1.0 - mask_ratio) + 1e-6))
        """Patches kept in every view that is not removed whole."""
        self.target = target
        self.loss_on = loss_on
        self.context_readout = context_readout
        self.state_dim = state_dim

        self.stem = build_stem(stem, patch_size)
        self.patch_embed = nn.Linear(self.stem.out_dim, embed_dim)
        self.view_embed = nn.Parameter(torch.zeros(num_views, embed_dim))
        self.register_buffer("pos_embed", sincos_2d(embed_dim, self.grid_size), persistent=False)
        self.blocks = _blocks(embed_dim, depth, num_heads, mlp_ratio)
        self.norm = nn.LayerNorm(embed_dim)

        self.decoder_embed = nn.Linear(embed_dim, decoder_embed_dim)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, decoder_embed_dim))
        self.decoder_view_embed = nn.Parameter(torch.zeros(num_views, decoder_embed_dim))
        self.register_buffer(
            "decoder_pos_embed", sincos_2d(decoder_embed_dim, self.grid_size), persistent=False
        )
        self.state_embed = nn.Linear(state_dim, decoder_embed_dim)
        self.decoder_blocks = _blocks(decoder_embed_dim, decoder_depth, decoder_num_heads, mlp_ratio)
        self.decoder_norm = nn.LayerNorm(decoder_embed_dim)
        self.patch_dim = self.stem.out_dim if target == "features" else 3 * patch_size**2
        """Channels of one patch's reconstruction target."""
        self.decoder_pred = nn.Linear(decoder_embed_dim, self.patch_dim)
        self._init_weights()

    # -- construction -----------------------------------------------------------------------------
    def _validate(self) -> None:
        c = self.config
        if c["num_views"] < 1:
            raise ValueError(f"MVMAE num_views must be >= 1; got {c['num_views']}")
        if c["patch_size"] < 1 or c["image_size"] < c["patch_size"] or c["image_size"] % c["patch_size"]:
            raise ValueError(
                f"MVMAE image_size {c['image_size']} must be a positive multiple of "
                f"patch_size {c['patch_size']}"
            )
        if c["stem"] not in STEMS:
            raise ValueError(f"MVMAE stem {c['stem']!r} is not one of {STEMS}")
        if c["target"] not in TARGETS:
            raise ValueError(f"MVMAE target {c['target']!r} is not one of {TARGETS}")
        if c["loss_on"] not in LOSS_ON:
            raise ValueError(f"MVMAE loss_on {c['loss_on']!r} is not one of {LOSS_ON}")
        if c["context_readout"] not in READOUTS:
            raise ValueError(f"MVMAE context_readout {c['context_readout']!r} is not one of {READOUTS}")
        if not 0.0 <= c["mask_ratio"] < 1.0:
            raise ValueError(f"MVMAE mask_ratio must be in [0, 1); got {c['mask_ratio']}")
        if c["masked_views"] < 0:
            raise ValueError(f"MVMAE masked_views must be >= 0; got {c['masked_views']}")
        if c["state_dim"] < 1:
            raise ValueError(f"MVMAE state_dim must be >= 1; got {c['state_dim']}")
        for width, heads, name in (
            (c["embed_dim"], c["num_heads"], "embed_dim/num_heads"),
            (c["decoder_embed_dim"], c["decoder_num_heads"], "decoder_embed_dim/decoder_num_heads"),
        ):
            if width % 4 or heads < 1 or width % heads:
                raise ValueError(
                    f"MVMAE {name} = {width}/{heads}: the width must be divisible by 4 (2D sin-cos) "
                    "and by the number of heads"
                )
        nothing_removed = c["mask_ratio"] == 0.0 and min(c["masked_views"], c["num_views"] - 1) == 0
        if c["loss_on"] == "masked" and nothing_removed:
            raise ValueError("MVMAE loss_on='masked' with nothing masked (mask_ratio 0, no view masking)")

    def _init_weights(self) -> None:
        for p in (self.view_embed, self.decoder_view_embed, self.mask_token):
            nn.init.normal_(p, std=0.02)
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    @property
    def context_dim(self) -> int:
        """D of the context C_t (the decoder's width)."""
        return self.decoder_embed.out_features

    @property
    def encoder_dim(self) -> int:
        """D_enc of :meth:`encode`'s tokens (the encoder's width)."""
        return self.patch_embed.out_features

    # -- pieces -----------------------------------------------------------------------------------
    def _check_images(self, images: torch.Tensor, name: str, max_views: int | None = None) -> None:
        s = self.image_size
        if images.dim() != 5 or images.shape[2:] != (3, s, s):
            raise ValueError(f"MVMAE {name} must be (B, n, 3, {s}, {s}); got {tuple(images.shape)}")
        if max_views is not None and not 1 <= images.shape[1] <= max_views:
            raise ValueError(f"MVMAE {name} holds {images.shape[1]} views; the model has {max_views}")
        if not images.is_floating_point():
            raise TypeError(f"MVMAE {name} must be float in [0, 1]; got {images.dtype} (divide uint8 by 255)")

    def _check_qpos(self, qpos: torch.Tensor, batch: int) -> None:
        if qpos.shape != (batch, self.state_dim):
            raise ValueError(
                f"MVMAE qpos must be (B, {self.state_dim}) = ({batch}, {self.state_dim}); "
                f"got {tuple(qpos.shape)}"
            )

    def embed(self, views: torch.Tensor, view_ids: torch.Tensor) -> torch.Tensor:
        """Stem + patch projection + view and position embeddings.

        views (B, n, 3, H, W) float [0, 1], view_ids (B, n) long -> tokens (B, n, N_p, D).
        """
        b, n = views.shape[:2]
        feats = self.stem(views.flatten(0, 1)).flatten(2).transpose(1, 2)  # (B*n, N_p, C) row-major
        tokens = self.patch_embed(feats).view(b, n, self.num_patches, -1)
        return tokens + self.pos_embed[None, None] + self.view_embed[view_ids][:, :, None]

    def run_encoder(self, tokens: torch.Tensor) -> torch.Tensor:
        """f_phi: (B, K, D) -> (B, K, D)."""
        for block in self.blocks:
            tokens = block(tokens)
        return self.norm(tokens)

    def run_decoder(self, latent: torch.Tensor, index: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        """g_phi up to its final norm.

        latent (B, K, D) encoder tokens, index (B, K) long their places in [0, V * N_p), qpos (B, S)
        -> hidden states (B, V * N_p, D_d) of every patch token (the state token is dropped).
        """
        b = latent.shape[0]
        x = self.decoder_embed(latent)
        full = self.mask_token.to(x.dtype).expand(b, self.num_views * self.num_patches, -1)
        full = full.scatter(1, index[..., None].expand(-1, -1, x.shape[-1]), x)
        full = full + (self.decoder_pos_embed[None] + self.decoder_view_embed[:, None]).flatten(0, 1)[None]
        x = torch.cat([self.state_embed(qpos)[:, None], full], dim=1)
        for block in self.decoder_blocks:
            x = block(x)
        return self.decoder_norm(x)[:, 1:]

    def patchify(self, images: torch.Tensor) -> torch.Tensor:
        """(B, V, 3, H, W) -> (B, V, N_p, p * p * 3), patches row-major, each patch (p, p, 3)."""
        b, v, c, _, _ = images.shape
        g, p = self.grid_size, self.patch_size
        x = images.reshape(b, v, c, g, p, g, p).permute(0, 1, 3, 5, 4, 6, 2)
        return x.reshape(b, v, g * g, p * p * c)

    def unpatchify(self, patches: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`patchify`: (B, V, N_p, p * p * 3) -> (B, V, 3, H, W)."""
        b, v = patches.shape[:2]
        g, p = self.grid_size, self.patch_size
        x = patches.reshape(b, v, g, g, p, p, 3).permute(0, 1, 6, 2, 4, 3, 5)
        return x.reshape(b, v, 3, g * p, g * p)

    @torch.no_grad()
    def make_target(self, images: torch.Tensor) -> torch.Tensor:
        """The reconstruction target of ``images`` (B, V, 3, H, W): (B, V, N_p, patch_dim), detached."""
        if self.target == "features":
            b, v = images.shape[:2]
            return (
                self.stem(images.flatten(0, 1)).flatten(2).transpose(1, 2).reshape(b, v, self.num_patches, -1)
            )
        patches = self.patchify(images)
        if self.target == "pixels_norm":
            mean = patches.mean(dim=-1, keepdim=True)
            var = patches.var(dim=-1, keepdim=True)
            patches = (patches - mean) / (var + 1e-6).sqrt()
        return patches

    def reconstruct_images(self, pred: torch.Tensor, images: torch.Tensor) -> torch.Tensor | None:
        """Predicted images (B, V, 3, H, W) clipped to [0, 1] for display, or None for ``features``.

        For ``pixels_norm`` each predicted patch is mapped back with the true patch's mean and variance
        (the model cannot know them), as MAE's visualisation does.
        """
        if self.target == "features":
            return None
        if self.target == "pixels_norm":
            true = self.patchify(images)
            pred = pred * (true.var(dim=-1, keepdim=True) + 1e-6).sqrt() + true.mean(dim=-1, keepdim=True)
        return self.unpatchify(pred).clamp(0.0, 1.0)

    def sample_mask(
        self, batch: int, device: torch.device, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Draw the dual masking for one batch.

        Returns ``visible_views`` (B, V - masked_views) long, the kept views in increasing order, and
        ``keep`` (B, V - masked_views, keep_per_view) long, the kept patch indices of each kept view.
        """
        v, n = self.num_views, self.num_patches
        view_order = torch.rand(batch, v, device=device, generator=generator).argsort(dim=1)
        visible_views = view_order[:, self.masked_views :].sort(dim=1).values
        patch_order = torch.rand(batch, v - self.masked_views, n, device=device, generator=generator).argsort(
            -1
        )
        return visible_views, patch_order[..., : self.keep_per_view]

    # -- API ----------------------------------------------------------------------------------------
    def forward(
        self, images: torch.Tensor, qpos: torch.Tensor, generator: torch.Generator | None = None
    ) -> MAEOutput:
        """Masked reconstruction (Eq. 1).

        images (B, V, 3, H, W) float [0, 1], qpos (B, S) normalised; ``generator`` (on the images'
        device) makes the masking reproducible.
        """
        self._check_images(images, "images")
        if images.shape[1] != self.num_views:
            raise ValueError(f"MVMAE images hold {images.shape[1]} views; the model has {self.num_views}")
        b = images.shape[0]
        self._check_qpos(qpos, b)
        visible_views, keep = self.sample_mask(b, images.device, generator)
        rows = torch.arange(b, device=images.device)[:, None]
        tokens = self.embed(images[rows, visible_views], visible_views)  # (B, V_vis, N_p, D)
        tokens = tokens.gather(2, keep[..., None].expand(-1, -1, -1, tokens.shape[-1]))
        index = (visible_views[..., None] * self.num_patches + keep).flatten(1)  # (B, V_vis * keep)
        latent = self.run_encoder(tokens.flatten(1, 2))
        hidden = self.run_decoder(latent, index, qpos)
        pred = self.decoder_pred(hidden).view(b, self.num_views, self.num_patches, self.patch_dim)

        mask = torch.ones(b, self.num_views * self.num_patches, dtype=torch.bool, device=images.device)
        mask = mask.scatter(1, index, False).view(b, self.num_views, self.num_patches)
        view_mask = torch.ones(b, self.num_views, dtype=torch.bool, device=images.device)
        view_mask = view_mask.scatter(1, visible_views, False)
        target = self.make_target(images)
        per_patch = (pred.float() - target.float()).pow(2).mean(dim=-1)  # (B, V, N_p)
        if self.loss_on == "masked":
            loss = (per_patch * mask).sum() / mask.sum()
        else:
            loss = per_patch.mean()
        return MAEOutput(loss=loss, pred=pred, target=target, mask=mask, view_mask=view_mask)

    def _check_view_ids(self, views: torch.Tensor, view_ids: torch.Tensor) -> None:
        b, n = views.shape[:2]
        if view_ids.shape != (b, n) or view_ids.dtype not in (torch.int64, torch.int32):
            raise ValueError(
                f"MVMAE view_ids must be integer (B, n) = ({b}, {n}); "
                f"got {view_ids.dtype} {tuple(view_ids.shape)}"
            )
        if bool(((view_ids < 0) | (view_ids >= self.num_views)).any()):
            raise ValueError(f"MVMAE view_ids must lie in [0, {self.num_views}); got {view_ids.tolist()}")
        if n > 1 and bool((view_ids.sort(dim=1).values.diff(dim=1) == 0).any()):
            raise ValueError(f"MVMAE view_ids repeat a view within a sample: {view_ids.tolist()}")

    def context(
        self, views: torch.Tensor, view_ids: torch.Tensor, qpos: torch.Tensor, readout: str | None = None
    ) -> torch.Tensor:
        """C_t = g_phi(f_phi(o_t^v), s_t): the estimated multi-view context.

        views (B, n, 3, H, W) float [0, 1], 1 <= n <= V, fully visible (no patch masking); view_ids
        (B, n) long, which view each is; qpos (B, S) normalised. Every patch of the views not given is a
        mask token. With ``readout`` ``"all"`` returns the decoder's final hidden states
        (B, V * N_p, D_d), view-major (token ``v * N_p + i`` is patch ``i`` of view ``v``); with
        ``"view_mean"`` their mean over the views (B, N_p, D_d). ``readout`` None: the model's
        ``context_readout``. Differentiable w.r.t. ``views``.
        """
        readout = self.context_readout if readout is None else readout
        if readout not in READOUTS:
            raise ValueError(f"MVMAE context readout {readout!r} is not one of {READOUTS}")
        self._check_images(views, "views", self.num_views)
        self._check_view_ids(views, view_ids)
        self._check_qpos(qpos, views.shape[0])
        view_ids = view_ids.long()
        latent = self.run_encoder(self.embed(views, view_ids).flatten(1, 2))
        patch = torch.arange(self.num_patches, device=views.device)
        index = (view_ids[..., None] * self.num_patches + patch).flatten(1)
        hidden = self.run_decoder(latent, index, qpos)
        if readout == "view_mean":
            return hidden.view(hidden.shape[0], self.num_views, self.num_patches, -1).mean(dim=1)
        return hidden

    def cross_view_distance(
        self, images: torch.Tensor, qpos: torch.Tensor, target: str = "seen"
    ) -> torch.Tensor:
        """How far the contexts of one frame seen from each single camera are apart (a scalar).

        images (B, V, 3, H, W) float [0, 1] (all views of the same instants), qpos (B, S) normalised.
        ``context(images[:, u])`` is computed for every camera u, and :func:`relative_distance`
        averaged over samples and over:

        - ``target="seen"``: every pair of cameras u != v, between the tokens of view v's block
          estimated from camera u and those of the same block when v itself is seen, the latter
          detached. It pulls the decoder's estimate of an unseen view toward what seeing that view
          gives, and never pulls a seen view's own tokens toward an estimate.
        - ``target="both"``: every pair u < v, between the two contexts, every token, no detaching.
          It can be lowered by making C_t ignore the image (measured in issue 45: with weight 0.1 the
          contexts' distance to another episode's image fell to 0.0005 in one epoch).
        - ``target="seen_ratio"``: the mean of ``"seen"``'s distances divided by the mean distance
          between the seen blocks of two samples of the batch (each sample against the next one,
          not detached): the in-batch form of ``bench/view_invariance.py``'s ratio. Making every
          context alike lowers numerator and denominator together, so it pays nothing (``"seen"`` at
          weight 0.1 shrank every distance fourfold in one epoch and raised the ratio).

        The paper assumes the decoder makes C_t nearly the same whichever camera was seen; pulling this
        down in pretraining is *beyond the paper* (issue 45). A relative distance and not a squared
        error, so that it cannot be lowered by shrinking the decoder's states (its final LayerNorm's
        gain). 0 when V = 1.
        """
        if target not in CONSISTENCY_TARGETS:
            raise ValueError(f"MVMAE cross-view target {target!r} is not one of {CONSISTENCY_TARGETS}")
        self._check_images(images, "images")
        if images.shape[1] != self.num_views:
            raise ValueError(f"MVMAE images hold {images.shape[1]} views; the model has {self.num_views}")
        b, v, n = images.shape[0], self.num_views, self.num_patches
        if v == 1:
            return images.new_zeros(())
        ids = torch.arange(v, device=images.device)
        contexts = [
            self.context(images[:, u : u + 1], ids[u].expand(b, 1), qpos, readout="all") for u in range(v)
        ]
        if target == "both":
            pairs = [relative_distance(contexts[a], contexts[c]) for a in range(v) for c in range(a + 1, v)]
            return torch.stack(pairs).mean()
        blocks = [c.view(b, v, n, -1) for c in contexts]  # blocks[u][:, w]: view w's tokens, u seen
        pairs = [
            relative_distance(blocks[u][:, w], blocks[w][:, w].detach())
            for u in range(v)
            for w in range(v)
            if u != w
        ]
        distance = torch.stack(pairs).mean()
        if target == "seen":
            return distance
        if b < 2:
            raise ValueError("MVMAE cross-view target 'seen_ratio' needs at least 2 samples a batch")
        spread = torch.stack(
            [relative_distance(blocks[w][:, w], blocks[w][:, w].roll(1, dims=0)) for w in range(v)]
        ).mean()
        return distance / (spread + 1e-8)

    def encode(self, views: torch.Tensor, view_ids: torch.Tensor) -> torch.Tensor:
        """Encoder-only tokens f_phi(o_t^v) (MAE-Encoder ablation).

        views (B, n, 3, H, W) float [0, 1], view_ids (B, n) long -> (B, n * N_p, D_enc).
        """
        self._check_images(views, "views", self.num_views)
        self._check_view_ids(views, view_ids)
        return self.run_encoder(self.embed(views, view_ids.long()).flatten(1, 2))
