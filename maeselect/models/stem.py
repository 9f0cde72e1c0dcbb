"""Convolutional feature extractors shared across views: images -> a grid of feature patches.

MV-MWM (and MAE-Select, Sec. 3.2: "we first extract convolutional feature maps") put a small
convolutional stem in front of the ViT instead of a linear patch projection. Each cell of the stem's
output grid *is* one patch: a stem of total stride ``s`` turns an (H, W) image into an
(H/s, W/s) grid, so ``patch_size`` is the stem's stride.

- ``"conv"``: ``patch_size = 2^k * r`` (r odd) is realised as ``k`` stride-2 3x3 convolutions
  (channels 32, 64, 128, 256, 256, ...) followed, when ``r > 1``, by one r x r convolution of
  stride r; each is followed by GroupNorm and GELU. Any integer patch size works; patch 16 is four
  stride-2 layers ending at 256 channels, patch 8 three ending at 128.
- ``"resnet"``: the first stages of a ResNet-18 from timm, cut where the output stride equals the
  patch size (2: the stem convolution, 4: layer1, 8: layer2, 16: layer3, 32: layer4). Other patch
  sizes are refused. BatchNorm is replaced by GroupNorm (batch statistics and the EMA/eval-time use
  downstream do not mix), and weights start random: no download happens.

Images enter in [0, 1] and are mapped to [-1, 1] inside the stem.
"""

from __future__ import annotations

from functools import partial

import torch
from torch import nn

STEMS = ("conv", "resnet")
RESNET_STAGES = {2: 0, 4: 1, 8: 2, 16: 3, 32: 4}
"""ResNet output stride -> timm ``features_only`` index of the stage ending at that stride."""


def _group_norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(min(8, channels), channels)


class ConvStem(nn.Module):
    """A small strided conv stem: (N, 3, H, W) in [0, 1] -> (N, out_dim, H/patch, W/patch)."""

    def __init__(self, patch_size: int, base_channels: int = 32, max_channels: int = 256):
        super().__init__()
        if patch_size < 1:
            raise ValueError(f"patch_size must be >= 1; got {patch_size}")
        layers: list[nn.Module] = []
        in_ch, ch, remaining = 3, base_channels, patch_size
        while remaining % 2 == 0:
            layers += [nn.Conv2d(in_ch, ch, 3, stride=2, padding=1), _group_norm(ch), nn.GELU()]
            in_ch, ch, remaining = ch, min(2 * ch, max_channels), remaining // 2
        if remaining > 1 or not layers:
            # The odd remainder of the stride (or stride 1) in one layer, kernel = stride.
            kernel, pad = (remaining, 0) if remaining > 1 else (3, 1)
            layers += [
                nn.Conv2d(in_ch, ch, kernel, stride=remaining, padding=pad),
                _group_norm(ch),
                nn.GELU(),
            ]
            in_ch = ch
        self.net = nn.Sequential(*layers)
        self.out_dim = in_ch
        self.stride = patch_size

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.net(images * 2.0 - 1.0)


class ResNetStem(nn.Module):
    """The first stage(s) of a ResNet-18 (timm): (N, 3, H, W) in [0, 1] -> (N, C, H/patch, W/patch)."""

    def __init__(self, patch_size: int):
        super().__init__()
        if patch_size not in RESNET_STAGES:
            raise ValueError(
                f"stem='resnet' supports patch sizes equal to a ResNet stage stride {sorted(RESNET_STAGES)}; "
                f"got {patch_size} (use stem='conv' for other patch sizes)"
            )
        import timm
        from timm.layers import GroupNorm

        self.net = timm.create_model(
            "resnet18",
            pretrained=False,
            features_only=True,
            out_indices=(RESNET_STAGES[patch_size],),
            norm_layer=partial(GroupNorm, 32),
        )
        self.out_dim = int(self.net.feature_info.channels()[-1])
        self.stride = int(self.net.feature_info.reduction()[-1])
        if self.stride != patch_size:
            raise RuntimeError(f"timm resnet18 stage stride {self.stride} != patch size {patch_size}")

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.net(images * 2.0 - 1.0)[-1]


def build_stem(stem: str, patch_size: int) -> ConvStem | ResNetStem:
    """The stem named ``stem`` ("conv" or "resnet") of total stride ``patch_size``."""
    if stem == "conv":
        return ConvStem(patch_size)
    if stem == "resnet":
        return ResNetStem(patch_size)
    raise ValueError(f"unknown stem {stem!r}; valid: {STEMS}")
