"""The ResNet-18 image encoder of the Diffusion Policy and ACT baselines (Tables 1 and 2).

Each view goes through a timm ResNet-18 trunk (stride 32, 512 channels; see ``stages``) and becomes
K tokens of width ``out_dim``, plus a learned embedding of its view id:

- ``spatial="avg"``: global average pool, one token a view (Diffusion Policy's ResNet features);
- ``spatial="softmax"``: spatial-softmax keypoints (expected x, y of ``num_keypoints`` heat maps, as
  robomimic / Diffusion Policy's hybrid encoder), one token a view;
- ``spatial="tokens"``: every cell of the feature map is a token, with fixed 2D sin-cos positions,
  ``(H/32) * (W/32)`` tokens a view (ACT's backbone features).

``stages`` keeps only the first residual stages of the trunk (4, the default, is the whole
ResNet-18). At the CPU size's 64 px frames the full trunk ends on a 2 x 2 map, where keypoints and
tokens carry almost no position; ``stages=2`` ends at stride 8 (an 8 x 8 map of 128 channels) for
about a third of the compute.

BatchNorm is replaced by GroupNorm (``num_channels / 16`` groups, as Diffusion Policy): batch
statistics do not survive the EMA of the weights used for evaluation, nor batches of one at inference.
"""

from __future__ import annotations

from pathlib import Path

import timm
import torch
import torch.nn.functional as F
from torch import nn

from maeselect.models.pos_embed import sincos_2d

SPATIAL = ("avg", "softmax", "tokens")
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
STAGE_CHANNELS = (64, 128, 256, 512)
"""Output channels of resnet18's residual stages layer1..layer4."""
STAGE_STRIDES = (4, 8, 16, 32)


def replace_batchnorm(module: nn.Module) -> nn.Module:
    """Replace every BatchNorm2d of ``module`` in place by a fresh GroupNorm(C / 16, C); returns it.

    The BatchNorm weights are discarded (as Diffusion Policy does after loading ImageNet weights):
    they were fitted to batch statistics that GroupNorm does not compute.
    """
    for name, child in module.named_children():
        if isinstance(child, nn.BatchNorm2d):
            channels = child.num_features
            setattr(module, name, nn.GroupNorm(max(channels // 16, 1), channels))
        else:
            replace_batchnorm(child)
    return module


def resnet18_trunk(pretrained: bool = False, weights: str | None = None) -> nn.Module:
    """timm's resnet18 without its pool and classifier: (B, 3, H, W) -> (B, 512, H/32, W/32).

    ``weights``: a local file of timm resnet18 weights (``.pth``, ``.bin`` or ``.safetensors``); it
    implies ``pretrained``. ``pretrained`` without ``weights`` downloads timm's ImageNet weights from
    the Hugging Face Hub (or its cache). Raises ``FileNotFoundError`` / ``RuntimeError`` naming the
    cause when they cannot be loaded.
    """
    options = dict(num_classes=0, global_pool="")
    if weights is not None:
        if not Path(weights).is_file():
            raise FileNotFoundError(f"ResNetEncoder: weights file {weights} does not exist")
        try:
            overlay = {"file": str(weights)}
            return timm.create_model("resnet18", pretrained=True, pretrained_cfg_overlay=overlay, **options)
        except Exception as err:
            raise RuntimeError(
                f"ResNetEncoder: could not load resnet18 weights from {weights}: {err}"
            ) from err
    if pretrained:
        try:
            return timm.create_model("resnet18", pretrained=True, **options)
        except Exception as err:
            raise RuntimeError(
                "ResNetEncoder(pretrained=True) could not load timm's ImageNet resnet18 weights from the "
                f"Hugging Face Hub or its cache ({type(err).__name__}: {err}). Without internet, download "
                "them elsewhere and pass weights=<path to the file>, or use pretrained=False (the default)."
            ) from err
    return timm.create_model("resnet18", pretrained=False, **options)


class SpatialSoftmax(nn.Module):
    """Keypoints of a feature map: (B, C, h, w) -> (B, 2 * num_keypoints) expected (x, y) in [-1, 1]."""

    def __init__(self, channels: int, num_keypoints: int):
        super().__init__()
        self.to_heatmaps = nn.Conv2d(channels, num_keypoints, kernel_size=1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        b, _, h, w = features.shape
        attention = F.softmax(self.to_heatmaps(features).flatten(2), dim=-1)  # (B, K, h*w)
        ys = torch.linspace(-1.0, 1.0, h, device=features.device, dtype=attention.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=features.device, dtype=attention.dtype)
        grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1).reshape(h * w, 2)
        return (attention @ grid).reshape(b, -1)


class ResNetEncoder(nn.Module):
    """Per-view ResNet-18 tokens with a learned view embedding: (B, n, 3, H, W) -> (B, n * K, out_dim).

    The trunk is shared across views by default (``share_backbone``, Diffusion Policy's
    ``share_rgb_model``): the view embedding tells the decoder which camera a token came from, and one
    trunk has half the parameters of two and sees twice the images. ``share_backbone=False`` gives each
    view its own trunk (Diffusion Policy's image configs), chosen per sample by ``view_ids``.

    Args:
        num_views: V, the size of the camera set (view ids are in [0, V)).
        out_dim: token width D.
        group_norm: replace BatchNorm by GroupNorm (True; BatchNorm is kept only if you ask).
        pretrained: start from timm's ImageNet weights (needs the Hub or its cache; see ``weights``).
        weights: local file of resnet18 weights to start from (implies ``pretrained``).
        spatial: ``"avg"`` (1 token a view), ``"softmax"`` (1 keypoint token a view) or ``"tokens"``
            (the whole feature map).
        num_keypoints: heat maps of ``spatial="softmax"``.
        share_backbone: one trunk for all views (True) or one per view.
        stages: residual stages of ResNet-18 kept, 1-4 (4: all; see the module docstring).
    """

    def __init__(
        self,
        num_views: int = 2,
        out_dim: int = 512,
        group_norm: bool = True,
        pretrained: bool = False,
        weights: str | None = None,
        spatial: str = "avg",
        num_keypoints: int = 32,
        share_backbone: bool = True,
        stages: int = 4,
    ):
        super().__init__()
        if stages not in (1, 2, 3, 4):
            raise ValueError(
                f"ResNetEncoder: stages must be 1, 2, 3 or 4 (residual stages kept); got {stages}"
            )
        if spatial not in SPATIAL:
            raise ValueError(f"ResNetEncoder: spatial={spatial!r} is not one of {SPATIAL}")
        if spatial == "tokens" and out_dim % 4:
            raise ValueError(f"ResNetEncoder: spatial='tokens' needs out_dim divisible by 4; got {out_dim}")
        if num_views < 1:
            raise ValueError(f"ResNetEncoder: num_views must be >= 1; got {num_views}")
        self.num_views = num_views
        self.out_dim = out_dim
        self.spatial = spatial
        self.share_backbone = share_backbone
        self.stride = STAGE_STRIDES[stages - 1]
        channels = STAGE_CHANNELS[stages - 1]

        def trunk() -> nn.Module:
            net = resnet18_trunk(pretrained, weights)
            for k in range(stages + 1, 5):  # the dropped stages' weights (pretrained or not) go too
                setattr(net, f"layer{k}", nn.Identity())
            return replace_batchnorm(net) if group_norm else net

        self.trunks = nn.ModuleList([trunk() for _ in range(1 if share_backbone else num_views)])
        if spatial == "avg":
            self.project = nn.Linear(channels, out_dim)
        elif spatial == "softmax":
            self.keypoints = SpatialSoftmax(channels, num_keypoints)
            self.project = nn.Linear(2 * num_keypoints, out_dim)
        else:
            self.project = nn.Conv2d(channels, out_dim, kernel_size=1)
        self.view_embed = nn.Embedding(num_views, out_dim)
        nn.init.normal_(self.view_embed.weight, std=0.02)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def tokens_per_view(self, height: int, width: int | None = None) -> int:
        """K for images of ``height x width`` pixels."""
        if self.spatial != "tokens":
            return 1
        width = height if width is None else width
        return -(-height // self.stride) * -(-width // self.stride)

    def _features(self, images: torch.Tensor, view_ids: torch.Tensor) -> torch.Tensor:
        """Trunk features (M, C, h, w) of ``images`` (M, 3, H, W) taken by cameras ``view_ids`` (M,)."""
        if self.share_backbone:
            return self.trunks[0](images)
        out = None
        for v in torch.unique(view_ids).tolist():
            rows = (view_ids == v).nonzero(as_tuple=True)[0]
            feats = self.trunks[v](images[rows])
            if out is None:
                out = feats.new_empty((images.shape[0], *feats.shape[1:]))
            out[rows] = feats
        return out

    def forward(self, views: torch.Tensor, view_ids: torch.Tensor) -> torch.Tensor:
        """Tokens (B, n * K, out_dim), view-major, of ``views`` (B, n, 3, H, W) float in [0, 1].

        ``view_ids`` (B, n) long: the camera index of each view.
        """
        if views.dim() != 5 or views.shape[2] != 3:
            raise ValueError(f"ResNetEncoder: views must be (B, n, 3, H, W); got {tuple(views.shape)}")
        if not views.is_floating_point():
            raise TypeError(
                f"ResNetEncoder: views must be float in [0, 1] (uint8 -> .float() / 255); got {views.dtype}"
            )
        b, n, _, h, w = views.shape
        if view_ids.shape != (b, n):
            raise ValueError(f"ResNetEncoder: view_ids must be ({b}, {n}); got {tuple(view_ids.shape)}")
        if view_ids.numel() and (int(view_ids.min()) < 0 or int(view_ids.max()) >= self.num_views):
            raise ValueError(
                f"ResNetEncoder: view ids must be in [0, {self.num_views}); got {view_ids.tolist()}"
            )
        images = (views.reshape(b * n, 3, h, w) - self.mean) / self.std
        ids = view_ids.reshape(b * n)
        feats = self._features(images, ids)  # (B*n, C, H / stride, W / stride)
        if self.spatial == "avg":
            tokens = self.project(feats.mean(dim=(2, 3)))[:, None]
        elif self.spatial == "softmax":
            tokens = self.project(self.keypoints(feats))[:, None]
        else:
            fh, fw = feats.shape[-2:]
            pos = sincos_2d(self.out_dim, fh, fw).to(feats.device, feats.dtype)
            tokens = self.project(feats).flatten(2).transpose(1, 2) + pos
        tokens = tokens + self.view_embed(ids)[:, None]
        return tokens.reshape(b, n * tokens.shape[1], self.out_dim)
