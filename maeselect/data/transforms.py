"""Image preprocessing of the data module: fit recorded frames to the configured size, then crop.

Two steps, in this order:

1. :func:`fit_frames` (once per frame): frames recorded at another resolution or aspect ratio (a real
   rig records 480x640) are optionally centre-cropped to a square (``square_crop``, keeps the aspect
   ratio, loses the sides) and resized with antialiased bilinear filtering to ``image_size`` squared.
   Without ``square_crop`` the full frame is squeezed to a square. Frames already at
   ``image_size`` x ``image_size`` are only transposed. With the RAM cache this runs once when an
   episode is loaded; without it, on every read.
2. :func:`crop_offsets` + :func:`crop` (per sample): random crop to ``crop_size`` in training, centre
   crop in validation (Diffusion Policy's augmentation), with one offset for all views and both
   chunks of a sample so the views stay registered to each other.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


def fit_frames(frames: np.ndarray, size: int, square_crop: bool = True) -> np.ndarray:
    """Fit stored frames to the configured square size.

    Args:
        frames: (N, H, W, 3) uint8, as stored in the episode file.
        size: output side ``image_size``.
        square_crop: centre-crop to ``min(H, W)`` squared before resizing (keeps the aspect ratio).

    Returns:
        (N, 3, size, size) uint8, channels first as in the batch contract.
    """
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames of shape {frames.shape}; expected (N, H, W, 3)")
    _, h, w, _ = frames.shape
    if square_crop and h != w:
        side = min(h, w)
        top, left = (h - side) // 2, (w - side) // 2
        frames = frames[:, top : top + side, left : left + side]
        h = w = side
    if (h, w) == (size, size):
        return np.ascontiguousarray(frames.transpose(0, 3, 1, 2))
    # (N, H, W, 3) seen as (N, 3, H, W) is channels-last: torch's uint8 antialiased bilinear kernel
    # runs on it directly, about 12x faster than converting to float (0.4 vs 4.9 ms a 480x480 frame).
    # Antialiasing matters when shrinking 480-pixel frames to 96: plain bilinear would alias.
    x = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2)
    x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
    return x.contiguous().numpy()


def crop_offsets(
    size: int, crop: int, random: bool, generator: torch.Generator | None = None
) -> tuple[int, int]:
    """Top-left corner of a ``crop`` x ``crop`` window in a ``size`` x ``size`` image.

    Random (uniform over all windows, from ``generator`` or torch's global RNG, which DataLoader
    seeds per worker) when ``random``; else centred as :func:`maeselect.contract.center_crop`.
    """
    if crop > size:
        raise ValueError(f"crop size {crop} is larger than the image size {size}")
    if not random:
        return (size - crop) // 2, (size - crop) // 2
    top, left = torch.randint(0, size - crop + 1, (2,), generator=generator).tolist()
    return int(top), int(left)


def crop(images: np.ndarray, top: int, left: int, size: int) -> np.ndarray:
    """Crop the last two (spatial) dims of ``images`` (..., H, W) to (..., size, size) at (top, left)."""
    return images[..., top : top + size, left : left + size]
