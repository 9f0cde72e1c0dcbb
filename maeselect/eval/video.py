"""Episode videos in the style of the paper's Figure 4: every candidate camera side by side, the
camera(s) the policy was given bright and framed, the others dimmed.

Frames are composed during the rollout (so an episode holds one (H, W_all, 3) array a step, not
one a camera) and written as H.264 mp4 through imageio's ffmpeg plugin, atomically.
"""

from __future__ import annotations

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


def compose(shots: dict[str, np.ndarray], cameras: Sequence[str], selected: Sequence[str]) -> np.ndarray:
    """Cameras side by side: (H, W, 3) uint8 each -> (H, n * W + (n - 1) * GAP, 3) uint8.

    ``selected`` cameras keep their brightness and get a coloured frame; the rest are dimmed.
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
        if i:
            panels.append(np.zeros((img.shape[0], GAP, 3), np.uint8))
        panels.append(img)
    return np.concatenate(panels, axis=1)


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
