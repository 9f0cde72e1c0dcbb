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

:func:`extract` goes the other way: one camera's copy of a per-camera policy (MAE-Select with
``phi_per_view`` and ``decoder_per_view``, or DP-Select) as a checkpoint that sees that camera
alone. ``bench/copy_swap.py`` uses both to ask whether a copy's weights, or the per-camera policy
around them, decide how it acts.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import torch

from maeselect.checkpoints import CheckpointError, rebuild_options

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


COPY_PREFIXES = (
    ("observation.", "observation.copies.{v}."),
    ("decoder.", "decoder.heads.{v}."),
    ("ema.0-", "ema.0-copies-{v}-"),  # EMA of networks()[0], the observation encoder
    ("ema.1-", "ema.1-heads-{v}-"),  # networks()[1], the decoder
)
"""Where a one-camera policy's entries live in a per-camera policy's state dict, as copy ``v``."""


def as_copy(state: dict, camera: int) -> dict:
    """A one-camera state dict's encoder, decoder and EMA entries under per-camera copy ``camera``."""
    out = {}
    for key, value in state.items():
        for alone, copied in COPY_PREFIXES:
            if key.startswith(alone):
                out[copied.format(v=camera) + key[len(alone) :]] = value
                break
    return out


def from_copy(state: dict, camera: int) -> dict:
    """Per-camera copy ``camera``'s entries of a per-camera state dict, as a one-camera state dict's."""
    out = {}
    for key, value in state.items():
        for alone, copied in COPY_PREFIXES:
            prefix = copied.format(v=camera)
            if key.startswith(prefix):
                out[alone + key[len(prefix) :]] = value
                break
    return out


def _options(ckpt: dict) -> dict:
    """A checkpoint's module options (its hyper-parameters), to change and record."""
    config = copy.deepcopy(ckpt["hyper_parameters"])
    config.pop("_instantiator", None)
    return config


def _build(config: dict, ckpt: dict, seed: int = 0):
    """A module of ``config``, with no MV-MAE pretraining file read when ``ckpt`` records the
    MV-MAE's architecture (its weights come from the state dict, loaded next)."""
    import warnings

    from lightning.pytorch.cli import instantiate_module

    from maeselect.policy_module import PolicyModule

    config = {**config, **rebuild_options(ckpt)}
    torch.manual_seed(seed)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="MV-MAE is freshly initialised")
        return instantiate_module(PolicyModule, config)


def _record(ckpt: dict, module, config: dict, **extra) -> dict:
    """A checkpoint dict (for ``torch.save``) of ``module`` built from ``config``."""
    ours = ckpt.get("maeselect", {})
    keep = {k: ours[k] for k in ("mvmae_config", "mae_cameras") if k in ours}
    return {
        "state_dict": module.state_dict(),
        "hyper_parameters": {**config, "_instantiator": ckpt["hyper_parameters"].get("_instantiator")},
        "pytorch-lightning_version": ckpt.get("pytorch-lightning_version"),
        "epoch": 0,
        "global_step": 0,
        "maeselect": {**keep, "spec": module.spec(), **extra},
    }


def extract(path: str | Path, camera: str) -> dict:
    """Camera ``camera``'s copy of a per-camera policy (``phi_per_view`` and ``decoder_per_view``) as
    a one-camera checkpoint (a dict to ``torch.save``): its encoder, decoder and EMA weights under a
    policy that sees that camera alone, as MAE-Diffusion or Diffusion Policy on it does.

    With :func:`compose`, the inverse: it asks whether a copy's weights, or the code that trained and
    runs them, decide how the copy acts. Raises :class:`CheckpointError` naming the file and what
    does not fit.
    """
    path = Path(path)
    ckpt = _load(path)
    hp = ckpt["hyper_parameters"]
    cameras = list(hp["cameras"])
    if not (hp.get("phi_per_view") and hp.get("decoder_per_view")):
        raise CheckpointError(
            f"extract: {path} has no per-camera copies (model.init_args.phi_per_view and "
            f"decoder_per_view are {hp.get('phi_per_view')}, {hp.get('decoder_per_view')}; both must be true)"
        )
    if camera not in cameras:
        raise CheckpointError(f"extract: camera {camera!r} is not among {path}'s cameras {cameras}")
    config = _options(ckpt)
    config.update(
        views=[camera],
        decoder_per_view=False,
        phi_per_view=False,
        phi_views=None,
        chunk_t_views="drawn",
        selector=None,
        objective="straight_through",
        objective_args=None,
    )
    module = _build(config, ckpt)
    state = module.state_dict()
    taken = from_copy(ckpt["state_dict"], cameras.index(camera))
    wanted = {key for key in state if key.startswith(tuple(alone for alone, _ in COPY_PREFIXES))}
    if set(taken) != wanted:
        odd = sorted(set(taken) ^ wanted)[:3]
        raise CheckpointError(f"extract: {path}'s copy of {camera!r} does not fit a one-camera policy: {odd}")
    state.update(taken)
    state.update({key: ckpt["state_dict"][key] for key in _normalizer_keys(ckpt)})
    module.load_state_dict(state)
    return _record(
        ckpt,
        module,
        config,
        train_seeds=ckpt.get("maeselect", {}).get("train_seeds"),
        extracted_from={camera: str(path)},
    )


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

    config = _options(first)
    config.update(
        views=None,
        decoder_per_view=True,
        phi_per_view=True,
        selector=copy.deepcopy(selector or DEFAULT_SELECTOR),
        objective="counterfactual",
        objective_args={"train_views": "all"},
    )
    module = _build(config, first, seed)
    module.set_stage(2)
    state = module.state_dict()
    for cam, (_, ckpt) in loaded.items():
        moved = as_copy(ckpt["state_dict"], cameras.index(cam))
        absent = sorted(set(moved) - set(state))[:3]
        if absent:
            raise CheckpointError(f"compose: {ckpts[cam]} has weights the composed policy lacks: {absent}")
        state.update(moved)
    state.update({key: first["state_dict"][key] for key in _normalizer_keys(first)})
    module.load_state_dict(state)
    seeds = [ckpt.get("maeselect", {}).get("train_seeds") for _, ckpt in loaded.values()]
    return _record(
        first,
        module,
        config,
        train_seeds=seeds[0] if all(s == seeds[0] for s in seeds) else None,
        composed_from={cam: str(path) for cam, (path, _) in loaded.items()},
    )


def save(checkpoint: dict, out: str | Path) -> Path:
    """Write ``checkpoint`` to ``out`` through a temporary file and a rename."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    torch.save(checkpoint, tmp)
    os.replace(tmp, out)
    return out
