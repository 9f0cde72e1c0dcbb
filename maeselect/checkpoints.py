"""Checkpoint formats and their errors: the one place both sides of the project read them from.

Two kinds of checkpoint leave a run, both ordinary Lightning files with one entry of ours:

- an MV-MAE pretraining checkpoint (:class:`maeselect.pretrain.MAEPretrainModule`) carries
  ``ckpt[CHECKPOINT_KEY] = {"config": MVMAE kwargs, "cameras": [...], "task": ...}`` and the
  weights as ``state_dict["mae.*"]``; :func:`read_mvmae_checkpoint` reads and checks it, and
  :func:`maeselect.models.pretrained.load_mvmae` rebuilds the MV-MAE from what it returns;
- a policy checkpoint (:class:`maeselect.policy_module.PolicyModule`) carries
  ``ckpt[POLICY_KEY] = {"spec", "train_seeds", "mvmae_config", "mae_cameras"}``
  (:func:`policy_record`); :func:`check_policy_checkpoint` refuses one that cannot serve the
  module it is loaded into, and :class:`maeselect.policy.CheckpointPolicy` reads it.

Every refusal is a :class:`CheckpointError` naming the file and what does not fit.

This module sits on the lowest floor (it imports only torch): the models, the LightningModules and
the inference policy all read checkpoints through it, so it may import none of them.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import torch

CHECKPOINT_KEY = "mvmae"
"""Top-level entry of a pretraining checkpoint: ``{"config": {...}, "cameras": [...], "task": ...}``."""
POLICY_KEY = "maeselect"
"""Top-level entry of a policy checkpoint: ``{"spec", "train_seeds", "mvmae_config", "mae_cameras"}``."""
MVMAE_CLASS_PATH = "maeselect.models.mvmae.MVMAE"


class CheckpointError(ValueError):
    """A checkpoint that cannot serve (wrong kind, unreadable, missing statistics, other task)."""


# -- MV-MAE pretraining checkpoints -------------------------------------------------------------------
def mvmae_options(config: dict) -> dict:
    """MVMAE constructor arguments from a config, bare or as ``{"class_path", "init_args"}``."""
    if "init_args" in config or "class_path" in config:
        if config.get("class_path", MVMAE_CLASS_PATH) not in (MVMAE_CLASS_PATH, "MVMAE"):
            raise ValueError(f"expected class_path {MVMAE_CLASS_PATH}; got {config.get('class_path')!r}")
        config = config.get("init_args", {})
    return dict(config)


def read_mvmae_checkpoint(
    ckpt_path: str | Path, map_location: str | torch.device = "cpu"
) -> tuple[dict, dict[str, torch.Tensor], list[str] | None]:
    """``(MVMAE options, MV-MAE state dict, camera names or None)`` of a pretraining checkpoint.

    The state dict's keys are the MV-MAE's own (``mae.`` stripped); the cameras, when recorded, are in
    the order of the MV-MAE's view ids. Raises ``FileNotFoundError`` when the file is missing and
    :class:`CheckpointError` when it is not a pretraining checkpoint (unreadable, no ``mvmae`` entry
    or no ``mae.*`` weights).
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
    cameras = ckpt[CHECKPOINT_KEY].get("cameras")
    return mvmae_options(ckpt[CHECKPOINT_KEY]["config"]), state, list(cameras) if cameras else None


# -- policy checkpoints ----------------------------------------------------------------------------
# A policy module is read by its attributes (``hparams``, ``cameras``, ``views``, ``decoder``,
# ``selector``, ``observation``), not imported: this module sits below it.


def policy_spec(module) -> dict:
    """What a checkpoint of the policy ``module`` is a policy *for*: task, cameras, views, method (the
    decoder's and selector's class names), sizes. Saved in every checkpoint; loading one into a
    module with another spec is refused (:func:`check_policy_checkpoint`)."""
    hp = module.hparams
    return {
        "task": hp.task,
        "cameras": list(module.cameras),
        "views": list(module.views) if module.views is not None else None,
        "observation": hp.observation,
        "phi_per_view": bool(hp.phi_per_view),
        "decoder": type(module.decoder).__name__,
        "selector": type(module.selector).__name__ if module.selector is not None else None,
        "chunk_size": int(hp.chunk_size),
        "image_size": int(hp.image_size),
        "state_dim": int(hp.state_dim),
        "action_dim": int(hp.action_dim),
    }


def policy_record(module, train_seeds: list[int] | None) -> dict:
    """What a checkpoint of the policy ``module`` carries beside its weights (``ckpt[POLICY_KEY]``):
    its spec, the demonstrations' seeds (evaluation refuses to test on them) and, with an MV-MAE, its
    architecture and camera order (its weights are in the state dict, so the pretraining file is not
    needed to rebuild the policy)."""
    record: dict = {"train_seeds": train_seeds, "spec": policy_spec(module)}
    mae = getattr(module.observation, "mae", None)
    if mae is not None:
        record["mvmae_config"] = dict(mae.config)
        record["mae_cameras"] = list(module.observation.mae_cameras)
    return record


def check_policy_checkpoint(checkpoint: dict, module, where: str) -> None:
    """Refuse a policy checkpoint that cannot serve ``module``: saved by a module of another spec,
    without normalisation statistics, or with another MV-MAE camera order (:func:`check_camera_order`).

    Refused before the weights load: Lightning's strict load would report only tensor names and
    shapes, and a checkpoint of another task or camera set may even load silently. ``where`` names
    the file in errors.
    """
    saved = checkpoint.get(POLICY_KEY, {}).get("spec")
    if saved:
        spec = policy_spec(module)
        diff = [k for k in saved if k in spec and saved[k] != spec[k]]
        if diff:
            lines = "; ".join(f"{k}: checkpoint {saved[k]!r}, this run {spec[k]!r}" for k in diff)
            raise CheckpointError(
                f"{where} is a policy of another configuration ({lines}); resume a run with the config "
                "it was trained with, or start a new run (model.init_args.* / data.init_args.*)"
            )
    obs = module.observation
    if getattr(obs, "mae_ids", None) is not None:
        mae_ckpt = module.hparams.mae_ckpt
        check_camera_order(checkpoint, obs.mae_ids, obs.mae_cameras, module.cameras, mae_ckpt, where)
    fitted = checkpoint.get("state_dict", {}).get("normalizer.fitted")
    if fitted is not None and not bool(fitted):
        raise CheckpointError(
            f"{where} carries no normalisation statistics (normalizer.fitted is false): it was saved "
            "before the data module's stats were loaded and can neither act nor resume"
        )


def demo_seeds(data_dir: str | Path | None) -> list[int] | None:
    """Seeds of the simulated demonstrations in ``data_dir`` (from its meta.json), if known: a policy
    checkpoint records them (:func:`policy_record`)."""
    meta = Path(data_dir) / "meta.json" if data_dir else None
    if meta is None or not meta.is_file():
        return None
    seeds = json.loads(meta.read_text()).get("seeds")
    return [int(s) for s in seeds] if seeds is not None else None


def check_camera_order(
    checkpoint: dict,
    mae_ids: torch.Tensor,
    mae_cameras: list[str],
    cameras: list[str],
    mae_ckpt: str | None,
    where: str,
) -> None:
    """Refuse a policy checkpoint whose MV-MAE camera order disagrees with this module's MV-MAE.

    ``mae_ids`` (V,) maps this module's ``cameras`` onto the views of its MV-MAE (order
    ``mae_cameras``), built from ``mae_ckpt``. Without a pretraining file (``mae_ckpt`` None, as a
    policy is rebuilt from its checkpoint) the checkpoint's saved order is the truth and loads with
    the weights; a checkpoint that records none (an older one) gets this module's order, with a
    warning.
    """
    state = checkpoint.get("state_dict", {})
    saved = state.get("observation.mae_ids")
    if saved is None:
        # Saved before the mapping was persisted: the order it trained with is unknown.
        warnings.warn(
            f"{where} does not record its MV-MAE camera order (saved by an older maeselect); "
            f"assuming this run's order {mae_cameras}",
            stacklevel=3,
        )
        state["observation.mae_ids"] = mae_ids.clone()
        return
    if mae_ckpt is not None and not torch.equal(saved.cpu(), mae_ids.cpu()):
        theirs = checkpoint.get(POLICY_KEY, {}).get("mae_cameras")
        raise CheckpointError(
            f"{where} maps the cameras {cameras} onto MV-MAE views {saved.tolist()}"
            + (f" (MV-MAE order {theirs})" if theirs else "")
            + f", but the MV-MAE of model.init_args.mae_ckpt={mae_ckpt} has the order "
            f"{mae_cameras} (views {mae_ids.tolist()}): its view embeddings would "
            "be read for the wrong cameras; use the MV-MAE the policy was trained with"
        )


def rebuild_options(ckpt: dict) -> dict:
    """Policy-module options that rebuild a policy checkpoint's MV-MAE from the architecture the
    checkpoint records (``ckpt["maeselect"]["mvmae_config"]``; its weights are in the state dict),
    so that the pretraining file need not exist on this machine; ``{}`` when it records none."""
    config = ckpt.get(POLICY_KEY, {}).get("mvmae_config")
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
