"""The pretrained MV-MAE (phi), rebuilt from its pretraining checkpoint without the pretraining module.

The file's format and its errors are :mod:`maeselect.checkpoints` (the lowest floor, which imports no
model); building the network from what it reads is the method side's, here.
"""

from __future__ import annotations

from pathlib import Path

import torch

from maeselect.checkpoints import CheckpointError, mvmae_options, read_mvmae_checkpoint
from maeselect.models.mvmae import MVMAE


def mvmae_from_config(config: dict) -> MVMAE:
    """An untrained MVMAE from its constructor arguments, bare or as ``{"class_path", "init_args"}``."""
    return MVMAE(**mvmae_options(config))


def load_mvmae(
    ckpt_path: str | Path, map_location: str | torch.device = "cpu", with_cameras: bool = False
) -> MVMAE | tuple[MVMAE, list[str]]:
    """Rebuild the pretrained MV-MAE from a pretraining checkpoint (no dataset needed).

    With ``with_cameras`` returns ``(mvmae, cameras)``, the camera names in the order of the MV-MAE's
    view ids. Raises ``FileNotFoundError`` when the file is missing and
    :class:`~maeselect.checkpoints.CheckpointError` when it is not a pretraining checkpoint
    (unreadable, no ``mvmae`` entry or no ``mae.*`` weights) or, with ``with_cameras``, has no camera
    names.
    """
    config, state, cameras = read_mvmae_checkpoint(ckpt_path, map_location)
    model = MVMAE(**config)
    model.load_state_dict(state)
    if not with_cameras:
        return model
    if not cameras:
        raise CheckpointError(
            f"{Path(ckpt_path)} does not record the camera names of its views (trained without cameras)"
        )
    return model, cameras
