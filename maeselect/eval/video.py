"""Episode videos in the style of the paper's Figure 4: every candidate camera side by side, the
camera(s) the policy was given bright and framed, the others dimmed, each labelled with its name.

Frames are composed during the rollout (so an episode holds one (H, W_all, 3) array a step, not
one a camera) and written as H.264 mp4 through imageio's ffmpeg plugin, atomically.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

DIM = 0.3
"""Brightness left to the cameras the policy did not see."""
FRAME_RGB = (255, 170, 0)
"""Colour of the frame around the selected camera(s)."""
GAP = 2
"""Black pixels between neighbouring cameras."""
LABEL_MIN_SIZE = 64
"""Panels smaller than this (policy-size thumbnails) get no name: the text would cover them."""


def compose(shots: dict[str, np.ndarray], cameras: Sequence[str], selected: Sequence[str]) -> np.ndarray:
    """Cameras side by side: (H, W, 3) uint8 each -> (H, n * W + (n - 1) * GAP, 3) uint8.

    ``selected`` cameras keep their brightness and get a coloured frame; the rest are dimmed.
    Panels of at least :data:`LABEL_MIN_SIZE` pixels carry the camera's name in their corner.
    """
    panels = []
    for i, cam in enumerate(cameras):
        img = np.asarray(shots[cam])
        if cam in selected:
            img = img.copy()
            b = max(1, img.shape[0] // 32)
            img[:b], img[-b:], img[:, :b], img[:, -b:] = FRAME_RGB, FRAME_RGB, FRAME_RGB, FRAME_RGB
        else:
            img = (img.astype(np.float32) * DIM).astype(np.uint8)
        if img.shape[0] >= LABEL_MIN_SIZE:
            img = _label(img, cam, bright=cam in selected)
        if i:
            panels.append(np.zeros((img.shape[0], GAP, 3), np.uint8))
        panels.append(img)
    return np.concatenate(panels, axis=1)


@functools.cache
def _font(size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


def _label(img: np.ndarray, text: str, bright: bool) -> np.ndarray:
    """``img`` with ``text`` in its top-left corner, on a dark box so it reads on any scene."""
    from PIL import Image, ImageDraw

    h = img.shape[0]
    font = _font(max(10, h // 14))
    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    pad = max(2, h // 48)
    x0, y0, x1, y1 = draw.textbbox((2 * pad, 2 * pad), text, font=font)
    draw.rectangle((x0 - pad, y0 - pad, x1 + pad, y1 + pad), fill=(0, 0, 0))
    draw.text((2 * pad, 2 * pad), text, font=font, fill=FRAME_RGB if bright else (170, 170, 170))
    return np.asarray(pil)


def _even(frame: np.ndarray) -> np.ndarray:
    """Pad to even height and width (H.264 with yuv420p needs them)."""
    h, w = frame.shape[:2]
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)))


def write_video(path: str | Path, frames: Sequence[np.ndarray], fps: int) -> Path:
    """Write ``frames`` ((H, W, 3) uint8, all the same shape) as an mp4 at ``fps``; returns the path."""
    import imageio.v2 as imageio

    if not frames:
        raise ValueError(f"no frames to write to {path}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        # macro_block_size=1: keep the size (the default 16 rescales small frames with a warning).
        with imageio.get_writer(
            tmp,
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=1,
        ) as writer:
            for frame in frames:
                writer.append_data(_even(frame))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
