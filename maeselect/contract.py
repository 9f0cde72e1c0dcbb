"""The one contract between the task side and the method side.

``maeselect.sim`` / ``maeselect.data`` (the task side) and ``maeselect.models`` (the method side)
never import each other; both import this module. It fixes three things:

1. **The batch** (training): :class:`ChunkBatch`, produced by ``maeselect.data`` and read by every
   model. Two consecutive chunks ``D_t`` and ``D_{t+T}`` of one demonstration (Algorithm 1, line 1).
2. **The observation** (evaluation and real robots): :class:`Observation`, what a policy receives at
   the start of each chunk, and :class:`Policy`, what it answers.
3. **Image preprocessing shared by both sides**: :func:`center_crop`, the evaluation-time crop the
   data module applies to validation batches and a policy applies to rendered frames.

Values are in physical units (radians, normalised gripper opening) everywhere in this contract;
normalisation happens inside the model (:mod:`maeselect.normalize`), so a checkpoint needs no dataset.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NotRequired, Protocol, TypedDict

import numpy as np
import torch


class ChunkBatch(TypedDict):
    """A batch of chunk pairs. ``B`` batch, ``V`` views (the configured camera set, in order),
    ``H, W`` image size after cropping, ``S`` state (qpos) dim, ``A`` action dim, ``T`` chunk size.

    Keys ending in ``next_`` hold chunk ``t+T``; they are present only when the data module is
    configured with ``pairs: true`` (MAE-Select); fixed-view baselines need only chunk ``t``.

    - ``images``: (B, V, 3, H, W) uint8, all views at time t (float only on the model's device).
    - ``qpos``: (B, S) float32, joint state s_t.
    - ``actions``: (B, T, A) float32, a_{t:t+T-1}; rows past the episode end repeat the last action.
    - ``is_pad``: (B, T) bool, True where the chunk ran past the episode's end (as ACT's is_pad).
    - ``next_images``, ``next_qpos``, ``next_actions``, ``next_is_pad``: the same at t+T.
    - ``episode``: (B,) int64 index of the episode in the data module's episode list.
    - ``t``: (B,) int64 start time of the first chunk.
    """

    images: torch.Tensor
    qpos: torch.Tensor
    actions: torch.Tensor
    is_pad: torch.Tensor
    episode: torch.Tensor
    t: torch.Tensor
    next_images: NotRequired[torch.Tensor]
    next_qpos: NotRequired[torch.Tensor]
    next_actions: NotRequired[torch.Tensor]
    next_is_pad: NotRequired[torch.Tensor]


@dataclass
class Observation:
    """What a policy sees at the start of a chunk.

    - ``images``: camera name -> (H, W, 3) uint8 frame, only the cameras the policy asked for.
    - ``qpos``: (S,) float joint state in physical units.
    - ``step``: control step index within the episode.
    """

    images: dict[str, np.ndarray]
    qpos: np.ndarray
    step: int = 0


@dataclass
class PolicyOutput:
    """What a policy answers: the action chunk to execute and the camera(s) to render next.

    - ``actions``: (T, A) float array in physical units (absolute joint targets).
    - ``next_views``: camera names the policy wants at the next chunk (one for MAE-Select).
    - ``info``: free-form diagnostics (for example view probabilities).
    """

    actions: np.ndarray
    next_views: list[str]
    info: dict = field(default_factory=dict)


class Policy(Protocol):
    """A closed-loop policy, usable by the simulator evaluation and a real robot's driver alike."""

    cameras: list[str]
    """All cameras the policy knows, in view-index order."""
    image_size: int
    """Side of the square frames the policy expects to receive (before its own centre crop)."""
    chunk_size: int

    def reset(self, seed: int) -> list[str]:
        """Start an episode; return the camera(s) to render for the first chunk."""
        ...

    def act(self, obs: Observation) -> PolicyOutput:
        """Answer the action chunk for ``obs`` and the camera(s) wanted for the next chunk."""
        ...


def center_crop(images: torch.Tensor, crop: int) -> torch.Tensor:
    """Centre-crop the last two (spatial) dims of ``images`` (..., H, W) to (..., crop, crop)."""
    h, w = images.shape[-2:]
    if crop > h or crop > w:
        raise ValueError(f"crop size {crop} is larger than the image ({h}x{w})")
    top, left = (h - crop) // 2, (w - crop) // 2
    return images[..., top : top + crop, left : left + crop]
