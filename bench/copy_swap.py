"""Weights or code: swap a camera's copy of a per-camera policy with a policy of that camera alone.

On ``box_in_bin_disturbance`` the `left` copy of a per-camera MAE-Select (a phi and a decoder per
camera) loses the carry that MAE-Diffusion on `left` makes (BENCHMARKS.md, issue 18), although both
are scored by the same closed loop. Two checkpoints separate the weights from the code around
them (the selecting policy's inference path, and so which training made them):

- ``<name>_alone``: copy ``--camera`` of ``--joint``, as a one-camera policy
  (:func:`maeselect.compose.extract`);
- ``<name>_inside``: ``--one`` (a policy of that camera alone) as that camera's copy of a per-camera
  policy whose other copies are ``--joint``'s (:func:`maeselect.compose.compose`; its selector is
  fresh, and a forced camera never asks it).

Each is evaluated with ``--schedules`` (default ``fixed:<camera>,expert:5:<camera>``) on the same
evaluation seeds by ``bench/view_schedule.py``, which writes
``bench/results/view_schedule_<task>_<name>_alone.json`` and ``..._inside.json``. A checkpoint that
acts as the policy its weights came from says the weights decide, so what differs is training.

    run=repro/box_in_bin_disturbance/epochs16/runs
    .venv/bin/python bench/copy_swap.py --camera left \\
        --joint $run/mae_select_cf_all_per_view_indep_s2/version_0/checkpoints/last.ckpt \\
        --one $run/mae_diffusion_left/version_0/checkpoints/last.ckpt --name swap_indep_s2
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
import view_schedule  # noqa: E402

from maeselect.checkpoints import CheckpointError  # noqa: E402
from maeselect.compose import compose, extract, save  # noqa: E402


def swapped(joint: Path, one: Path, camera: str, work: Path, name: str) -> dict[str, Path]:
    """Write ``<name>_alone.ckpt`` and ``<name>_inside.ckpt`` into ``<work>/<task>/swap`` (see the
    module doc)."""
    if not joint.is_file():
        raise CheckpointError(f"--joint {joint} does not exist")
    hp = torch.load(joint, map_location="cpu", weights_only=False)["hyper_parameters"]
    out = work / hp["task"] / "swap"
    alone = save(extract(joint, camera), out / f"{name}_alone.ckpt")
    with tempfile.TemporaryDirectory() as tmp:
        # The other cameras' copies keep --joint's weights: each leaves as a one-camera checkpoint.
        parts = {c: save(extract(joint, c), Path(tmp) / f"{c}.ckpt") for c in hp["cameras"] if c != camera}
        inside = save(compose({**parts, camera: one}), out / f"{name}_inside.ckpt")
    return {"alone": alone, "inside": inside}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--joint", required=True, help="a per-camera policy (phi_per_view, decoder_per_view)")
    ap.add_argument("--one", required=True, help="a policy of --camera alone, same task and sizes")
    ap.add_argument("--camera", required=True)
    ap.add_argument("--name", required=True, help="names the two checkpoints and their results")
    ap.add_argument(
        "--schedules", help="for bench/view_schedule.py (default fixed:<camera>,expert:5:<camera>)"
    )
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--work", default=str(ROOT / "repro"), help="the checkpoints go to <work>/<task>/swap")
    a = ap.parse_args(argv)
    joint, one = Path(a.joint), Path(a.one)
    try:
        paths = swapped(joint, one, a.camera, Path(a.work), a.name)
    except CheckpointError as e:
        print(f"copy_swap: {e}", file=sys.stderr)
        return 2
    schedules = a.schedules or f"fixed:{a.camera},expert:5:{a.camera}"
    for which, path in paths.items():
        print(f"{which}: {path}", flush=True)
        args = ["--ckpt", str(path), "--schedules", schedules, "--name", f"{a.name}_{which}"]
        view_schedule.main([*args, "--episodes", str(a.episodes), "--work", a.work])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
