"""Does any phase of a task need the other camera? What each camera sees of the object, per phase.

View choice can only pay where the best fixed camera loses sight of what the next move needs.
This replays the scripted expert on held-out seeds (from 900000, as ``bench/view_oracle.py``) and,
at every step, renders each camera's segmentation (MuJoCo's object ids, no colours) to count the
pixels of the task's object and of its goal (for the box tasks the box and the container). Per
task phase (the stage the state has reached: start, reached, grasped, ...) it reports, for each
camera:

- ``visible``: the fraction of steps on which at least ``--min-pixels`` of the object show;
- ``pixels``: the object's mean visible area, as a fraction of the frame;
- the same two for the goal.

A camera that sees the object in every phase of every task leaves a selector nothing to find that
this camera, fixed, does not already give. Nothing is trained; it takes about a minute a task.

    .venv/bin/python bench/view_visibility.py       # the box tasks and phone_on_base, every camera

Writes ``bench/results/view_visibility.json`` and a picture beside it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from maeselect.eval.plots import save_figure  # noqa: E402
from maeselect.eval.report import write_json  # noqa: E402

RESULTS = ROOT / "bench" / "results"
HELDOUT_SEED = 900_000

BODIES = {
    "box_in_bin": ("box", "container"),
    "box_in_bin_disturbance": ("box", "container"),
    "box_in_cabinet": ("box", "container"),
    "box_in_bin_screen": ("box", "container"),
    "phone_on_base": ("phone", "base"),
}
"""The (object, goal) bodies of each task this script knows; ``--bodies`` names them for others."""


def measure(task_id: str, cameras: list[str] | None, episodes: int, size: int, min_pixels: int,
            bodies: tuple[str, ...] | None) -> dict:
    """Per phase and camera, how often and how much the object and the goal are visible."""
    from tqdm import tqdm

    from maeselect.sim.base import TaskError
    from maeselect.sim.registry import make

    task = make(task_id)
    cameras = task.check_cameras(cameras or list(task.cameras))
    bodies = bodies or BODIES.get(task_id)
    if bodies is None:
        raise SystemExit(f"--bodies: no default for {task_id!r}; give the object's and the goal's body names")
    phases = ["start", *task.reward_stages]
    # per phase: its steps; per phase and camera: steps with each body visible, and its summed pixels (B,)
    steps = {p: 0 for p in phases}
    seen = {p: {c: np.zeros(len(bodies)) for c in cameras} for p in phases}
    area = {p: {c: np.zeros(len(bodies)) for c in cameras} for p in phases}
    t0 = time.time()
    try:
        try:  # a wrong body name fails here, before any episode runs
            task.body_pixels(cameras[0], bodies, size)
        except TaskError as e:
            raise SystemExit(f"--bodies: {e}") from None
        for seed in tqdm(range(HELDOUT_SEED, HELDOUT_SEED + episodes), desc=task_id, unit="ep"):
            plan = np.asarray(task.expert_actions(seed), dtype=np.float64)
            task.reset(seed)
            for action in plan:
                task.step(action)
                phase = phases[min(int(task.reward()), len(phases) - 1)]
                steps[phase] += 1
                for c in cameras:
                    px = np.asarray(task.body_pixels(c, bodies, size), dtype=np.float64)
                    seen[phase][c] += px >= min_pixels
                    area[phase][c] += px
    finally:
        task.close()
    frame = float(size * size)
    table = {}
    for p in phases:
        if steps[p] == 0:
            continue
        table[p] = {"steps": steps[p]}
        for c in cameras:
            table[p][c] = {
                f"{b}_{k}": round(float(v[i]), 4)
                for i, b in enumerate(bodies)
                for k, v in (("visible", seen[p][c] / steps[p]), ("pixels", area[p][c] / steps[p] / frame))
            }
    return {"cameras": cameras, "bodies": list(bodies), "episodes": episodes, "phases": table,
            "seconds": round(time.time() - t0, 1)}


def plot(results: dict, path: Path) -> Path:
    """One column per task: the fraction of steps with the object (top row) and the goal (bottom row)
    visible, per phase, one bar per camera."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(results["tasks"])
    fig, axes = plt.subplots(2, len(tasks), figsize=(4.2 * len(tasks), 5.6), squeeze=False)
    for col, t in enumerate(tasks):
        r = results["tasks"][t]
        phases = list(r["phases"])
        width = 0.8 / len(r["cameras"])
        for row, body in enumerate(r["bodies"]):
            ax = axes[row][col]
            for j, c in enumerate(r["cameras"]):
                vals = [r["phases"][p][c][f"{body}_visible"] for p in phases]
                ax.bar(np.arange(len(phases)) + j * width, vals, width, label=c)
            ax.set_xticks(np.arange(len(phases)) + 0.4 - width / 2, phases, rotation=30, fontsize=8)
            ax.set_ylim(0, 1.3)
            ax.set_yticks([0, 0.5, 1])
            ax.set_title(f"{t}: the {body}", fontsize=9)
            if col == 0:
                ax.set_ylabel("steps with it visible")
            ax.legend(fontsize=7, ncol=len(r["cameras"]), loc="upper center", frameon=False)
    fig.tight_layout()
    return save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", default=",".join(BODIES))
    ap.add_argument("--cameras", help="comma-separated (default: every camera of each task)")
    ap.add_argument("--bodies", help="object,goal body names (default: known per task)")
    ap.add_argument("--episodes", type=int, default=10, help="held-out expert episodes per task (10)")
    ap.add_argument("--size", type=int, default=64, help="frame size rendered (64, the tables' crop)")
    ap.add_argument("--min-pixels", type=int, default=4, help="pixels that count as visible (4)")
    ap.add_argument("--out", default=str(RESULTS / "view_visibility.json"))
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.size < 8 or args.min_pixels < 1:
        raise SystemExit("--episodes and --min-pixels must be at least 1, --size at least 8")
    cameras = args.cameras.split(",") if args.cameras else None
    bodies = tuple(args.bodies.split(",")) if args.bodies else None
    cmd = "python bench/view_visibility.py " + " ".join(argv if argv is not None else sys.argv[1:])
    results = {"command": cmd.strip(), "size": args.size, "min_pixels": args.min_pixels,
               "heldout_seed": HELDOUT_SEED, "tasks": {}}
    out = Path(args.out)
    for t in args.tasks.split(","):
        results["tasks"][t] = measure(t, cameras, args.episodes, args.size, args.min_pixels, bodies)
        write_json(out, results)  # after every task, so a cut-off run keeps what it measured
    plot(results, out.with_suffix(".png"))
    for t, r in results["tasks"].items():
        obj = r["bodies"][0]
        for p, row in r["phases"].items():
            vis = "  ".join(f"{c} {row[c][f'{obj}_visible']:.2f}" for c in r["cameras"])
            print(f"{t:24s} {p:8s} ({row['steps']:4d} steps)  {obj} visible: {vis}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
