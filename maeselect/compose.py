"""One view-choosing policy from one-camera checkpoints: DP-Select built from trained Diffusion Policies.

On ``box_in_bin_screen`` two separately trained one-camera Diffusion Policies, handed over at the
grasp by a fixed rule, beat both fixed cameras (BENCHMARKS.md, issue 18). Trained jointly under a
selector (``configs/<task>_dp_select.yaml``), the same two policies come out weaker: the joint
`top` copy never reaches the box on its own. :func:`compose` keeps the policies that won and adds
only the selector: copy v of a :class:`~maeselect.models.per_view_observation.PerViewObservation`
and head v of a :class:`~maeselect.models.decoders.per_view.PerViewDecoder` get the weights (and
the EMA weights) of the checkpoint trained on camera v alone. The selector starts fresh; train it
with the closed-loop stage (``bench/selector_rollouts.py``), which leaves the policies as they are.

    python bench/compose_select.py --ckpt top=runs/dp_top/.../last.ckpt \\
        --ckpt left=runs/dp_left/.../last.ckpt --out dp_select_composed.ckpt

Every input must be a one-camera policy of the same task, camera set, sizes, observation encoder
and decoder, trained on the same demonstrations (equal normalisation statistics), and together
they must cover every camera. Not the paper's method.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import torch

from maeselect.checkpoints import CheckpointError

SAME = ("task", "cameras", "chunk_size", "image_size", "frame_size", "state_dim", "action_dim",
        "observation", "normalization", "decoder", "resnet", "mvmae")  # fmt: skip
"""Hyper-parameters every composed checkpoint must share."""

DEFAULT_SELECTOR = {
    "class_path": "maeselect.models.selector.ViewSelector",
    "init_args": {"hidden": 64, "depth": 2, "heads": 4},
}


def _load(path: Path) -> dict:
    if not path.is_file():
        raise CheckpointError(f"compose: checkpoint {path} does not exist")
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if "decoder" not in ckpt.get("hyper_parameters", {}):
        raise CheckpointError(f"compose: {path} is not a policy checkpoint (no model hyper-parameters)")
    return ckpt


def _normalizer_keys(ckpt: dict) -> list[str]:
    """The normalisation statistics in a policy checkpoint's state dict."""
    return [key for key in ckpt["state_dict"] if key.startswith("normalizer.")]


def _moved(state: dict, camera: int) -> dict:
    """A one-camera state dict's encoder, decoder and EMA entries under per-camera copy ``camera``."""
    out = {}
    for key, value in state.items():
        if key.startswith("observation."):
            out[f"observation.copies.{camera}.{key[len('observation.'):]}"] = value
        elif key.startswith("decoder."):
            out[f"decoder.heads.{camera}.{key[len('decoder.'):]}"] = value
        elif key.startswith("ema.0-"):  # EMA of networks()[0], the observation encoder
            out[f"ema.0-copies-{camera}-{key[len('ema.0-'):]}"] = value
        elif key.startswith("ema.1-"):  # networks()[1], the decoder
            out[f"ema.1-heads-{camera}-{key[len('ema.1-'):]}"] = value
    return out


def compose(ckpts: dict[str, str | Path], selector: dict | None = None, seed: int = 0) -> dict:
    """A DP-Select checkpoint (a dict to ``torch.save``) from one checkpoint per camera.

    Args:
        ckpts: camera name -> a checkpoint of a policy that sees that camera alone.
        selector: the selector's ``class_path`` and ``init_args`` (default :data:`DEFAULT_SELECTOR`,
            the CPU size).
        seed: seeds the fresh selector's weights.
    Raises:
        CheckpointError: naming the file and the setting that does not fit.
    """
    from lightning.pytorch.cli import instantiate_module

    from maeselect.policy_module import PolicyModule

    loaded = {cam: (Path(p), _load(Path(p))) for cam, p in ckpts.items()}
    first_path, first = next(iter(loaded.values()))
    hp = first["hyper_parameters"]
    cameras = list(hp["cameras"])
    missing = [c for c in cameras if c not in loaded]
    unknown = [c for c in loaded if c not in cameras]
    if missing or unknown:
        raise CheckpointError(
            f"compose: the policies' cameras are {cameras}; give one checkpoint for each "
            f"(missing {missing}, not among them {unknown})"
        )
    for cam, (path, ckpt) in loaded.items():
        theirs = ckpt["hyper_parameters"]
        if list(theirs.get("views") or []) != [cam]:
            raise CheckpointError(
                f"compose: {path} was given for camera {cam!r} but sees {theirs.get('views')} "
                "(model.init_args.views): each checkpoint must be a policy of its camera alone"
            )
        for key in SAME:
            if theirs.get(key) != hp.get(key):
                raise CheckpointError(
                    f"compose: {path} differs from {first_path} in model.init_args.{key} "
                    f"({theirs.get(key)!r} against {hp.get(key)!r})"
                )
        for key in _normalizer_keys(first):
            a, b = ckpt["state_dict"].get(key), first["state_dict"][key]
            if a is None or not torch.equal(a, b):
                raise CheckpointError(
                    f"compose: {path} and {first_path} were trained on different data ({key} differs)"
                )

    config = copy.deepcopy(hp)
    config.pop("_instantiator", None)
    config.update(
        views=None,
        decoder_per_view=True,
        phi_per_view=True,
        selector=copy.deepcopy(selector or DEFAULT_SELECTOR),
        objective="counterfactual",
        objective_args={"train_views": "all"},
    )
    torch.manual_seed(seed)
    module = instantiate_module(PolicyModule, config)
    module.set_stage(2)
    state = module.state_dict()
    for cam, (_, ckpt) in loaded.items():
        moved = _moved(ckpt["state_dict"], cameras.index(cam))
        absent = sorted(set(moved) - set(state))[:3]
        if absent:
            raise CheckpointError(f"compose: {ckpts[cam]} has weights the composed policy lacks: {absent}")
        state.update(moved)
    state.update({key: first["state_dict"][key] for key in _normalizer_keys(first)})
    module.load_state_dict(state)
    seeds = [ckpt.get("maeselect", {}).get("train_seeds") for _, ckpt in loaded.values()]
    return {
        "state_dict": module.state_dict(),
        "hyper_parameters": {**config, "_instantiator": hp.get("_instantiator")},
        "pytorch-lightning_version": first.get("pytorch-lightning_version"),
        "epoch": 0,
        "global_step": 0,
        "maeselect": {
            "train_seeds": seeds[0] if all(s == seeds[0] for s in seeds) else None,
            "spec": module.spec(),
            "composed_from": {cam: str(path) for cam, (path, _) in loaded.items()},
        },
    }


def save(checkpoint: dict, out: str | Path) -> Path:
    """Write ``checkpoint`` to ``out`` through a temporary file and a rename."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    torch.save(checkpoint, tmp)
    os.replace(tmp, out)
    return out
