"""Checkpoint formats and their errors: the one place both sides of the project read them from.

Two kinds of checkpoint leave a run, both ordinary Lightning files with one entry of ours:

- an MV-MAE pretraining checkpoint (:class:`maeselect.pretrain.MAEPretrainModule`) carries
  ``ckpt[CHECKPOINT_KEY] = {"config": MVMAE kwargs, "cameras": [...], "task": ...}`` and the
  weights as ``state_dict["mae.*"]``; :func:`load_mvmae` rebuilds the MV-MAE from it;
- a policy checkpoint (:class:`maeselect.policy_module.PolicyModule`) is read by
  :class:`maeselect.policy.CheckpointPolicy`; both raise :class:`CheckpointError` when a file
  cannot serve.

This module sits below the models and the LightningModules (it imports only torch and the MV-MAE),
so the method side can load a pretrained MV-MAE without importing the pretraining LightningModule.
"""

from __future__ import annotations

from pathlib import Path

import torch

from maeselect.models.mvmae import MVMAE

CHECKPOINT_KEY = "mvmae"
"""Top-level entry of a pretraining checkpoint: ``{"config": {...}, "cameras": [...], "task": ...}``."""
MVMAE_CLASS_PATH = "maeselect.models.mvmae.MVMAE"


class CheckpointError(ValueError):
    """A checkpoint that cannot serve (wrong kind, unreadable, missing statistics, other task)."""


def mvmae_from_config(config: dict) -> MVMAE:
    """An untrained MVMAE from its constructor arguments, bare or as ``{"class_path", "init_args"}``."""
    if "init_args" in config or "class_path" in config:
        if config.get("class_path", MVMAE_CLASS_PATH) not in (MVMAE_CLASS_PATH, "MVMAE"):
            raise ValueError(f"expected class_path {MVMAE_CLASS_PATH}; got {config.get('class_path')!r}")
        config = config.get("init_args", {})
    return MVMAE(**config)


def load_mvmae(
    ckpt_path: str | Path, map_location: str | torch.device = "cpu", with_cameras: bool = False
) -> MVMAE | tuple[MVMAE, list[str]]:
    """Rebuild the pretrained MV-MAE from a pretraining checkpoint (no dataset needed).

    With ``with_cameras`` returns ``(mvmae, cameras)``, the camera names in the order of the MV-MAE's
    view ids. Raises ``FileNotFoundError`` when the file is missing and :class:`CheckpointError` when
    it is not a pretraining checkpoint (unreadable, no ``mvmae`` entry or no ``mae.*`` weights) or has
    no camera names.
    """
    path = Path(ckpt_path)
    if not path.is_file():
        raise FileNotFoundError(f"MV-MAE checkpoint {path} does not exist")
    try:
        # Lightning checkpoints carry hyperparameter objects that weights_only loading refuses.
        ckpt = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as e:  # a truncated or foreign file: say which
        raise CheckpointError(f"{path} is not a readable PyTorch checkpoint: {e}") from e
    if not isinstance(ckpt, dict) or CHECKPOINT_KEY not in ckpt or "state_dict" not in ckpt:
        keys = sorted(ckpt)[:10] if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(
            f"{path} is not an MV-MAE pretraining checkpoint (as written by "
            "maeselect.pretrain.MAEPretrainModule): "
            f"it has no {CHECKPOINT_KEY!r} entry; top-level keys: {keys}"
        )
    state = {k[len("mae.") :]: v for k, v in ckpt["state_dict"].items() if k.startswith("mae.")}
    if not state:
        raise CheckpointError(
            f"{path} has an {CHECKPOINT_KEY!r} entry but no 'mae.*' weights in its state_dict"
        )
    model = mvmae_from_config(ckpt[CHECKPOINT_KEY]["config"])
    model.load_state_dict(state)
    if not with_cameras:
        return model
    cameras = ckpt[CHECKPOINT_KEY].get("cameras")
    if not cameras:
        raise CheckpointError(
            f"{path} does not record the camera names of its views (trained without cameras)"
        )
    return model, list(cameras)


def rebuild_options(ckpt: dict) -> dict:
    """Policy-module options that rebuild a policy checkpoint's MV-MAE from the architecture the
    checkpoint records (``ckpt["maeselect"]["mvmae_config"]``; its weights are in the state dict),
    so that the pretraining file need not exist on this machine; ``{}`` when it records none."""
    config = ckpt.get("maeselect", {}).get("mvmae_config")
    if config is None:
        return {}
    return {"mae_ckpt": None, "mvmae": without_dims(config)}


def without_dims(config: dict) -> dict:
    """MVMAE options minus those the policy module supplies itself."""
    return {k: v for k, v in config.items() if k not in ("image_size", "state_dim")}


def run_name(path: str | Path) -> str:
    """A short name for a checkpoint file: its run folder when the path is Lightning's
    ``<run>/version_<n>/checkpoints/<file>.ckpt`` layout, else the file's stem.

    Result files of the bench scripts are named by it, so two checkpoints of one run (``last``,
    ``epoch=...``) share a name only through their run folder.
    """
    p = Path(path)
    parts = p.parts
    if len(parts) >= 4 and parts[-2] == "checkpoints" and parts[-3].startswith("version_"):
        return parts[-4]
    return p.stem
