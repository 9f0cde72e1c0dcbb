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
this camera, fixed, does not already give. Per body and phase, ``headroom`` says how much room there
is, episode by episode (each episode's fraction of that phase's steps with the body visible):

- ``fixed``: per camera, that fraction averaged over the episodes that reach the phase;
- ``best_fixed`` and ``best_fixed_camera``: the best of those, what one camera fixed for every
  episode gives;
- ``per_episode_best``: the fraction of the camera that sees the body most in each episode,
  averaged (what a camera chosen per episode gives);
- ``episodes_seen``: per camera, the fraction of episodes in which it sees the body in at least
  half of the phase's steps.

Nothing is trained; it takes about a minute a task.

    .venv/bin/python -m bench view_visibility       # the box tasks and phone_on_base, every camera
    .venv/bin/python -m bench view_visibility --tasks suite --episodes 20   # the view-choice suite

Writes ``bench/results/view_visibility.json`` and a picture beside it; ``--tasks suite`` (the tasks
of ``maeselect.sim.view_suite``) writes ``view_visibility_<task>.json`` and its picture per task.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from bench.paths import RESULTS
from maeselect.eval.plots import save_figure
from maeselect.eval.report import write_json

HELDOUT_SEED = 900_000

BODIES = {
    "box_in_bin": ("box", "container"),
    "box_in_bin_disturbance": ("box", "container"),
    "box_in_cabinet": ("box", "container"),
    "box_in_bin_screen": ("box", "container"),
    "phone_on_base": ("phone", "base"),
    "peek_pick": ("box", "container"),
    "peek_bin": ("box", "container"),
    "peek_two_bins": ("box", "container"),
}
"""The (object, goal) bodies of each task this script knows; ``--bodies`` names them for others."""


def measure(
    task_id: str,
    cameras: list[str] | None,
    episodes: int,
    size: int,
    min_pixels: int,
    bodies: tuple[str, ...] | None,
) -> dict:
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
    # per episode and phase: its steps, and per camera the steps with each body visible (B,) and the
    # summed pixels (B,)
    episodes_seen: list[dict[str, dict]] = []
    t0 = time.time()
    try:
        try:  # a wrong body name fails here, before any episode runs
            task.body_pixels(cameras[0], bodies, size)
        except TaskError as e:
            raise SystemExit(f"--bodies: {e}") from None
        for seed in tqdm(range(HELDOUT_SEED, HELDOUT_SEED + episodes), desc=task_id, unit="ep"):
            plan = np.asarray(task.expert_actions(seed), dtype=np.float64)
            task.reset(seed)
            ep = {
                p: {
                    "steps": 0,
                    "seen": {c: np.zeros(len(bodies)) for c in cameras},
                    "area": {c: np.zeros(len(bodies)) for c in cameras},
                }
                for p in phases
            }
            for action in plan:
                task.step(action)
                row = ep[phases[min(int(task.reward()), len(phases) - 1)]]
                row["steps"] += 1
                for c in cameras:
                    px = np.asarray(task.body_pixels(c, bodies, size), dtype=np.float64)
                    row["seen"][c] += px >= min_pixels
                    row["area"][c] += px
            episodes_seen.append(ep)
    finally:
        task.close()
    return {
        "cameras": cameras,
        "bodies": list(bodies),
        "episodes": episodes,
        "phases": summarize(episodes_seen, phases, cameras, list(bodies), size),
        "seconds": round(time.time() - t0, 1),
    }


def summarize(
    per_episode: list[dict], phases: list[str], cameras: list[str], bodies: list[str], size: int
) -> dict:
    """The table of :func:`measure` from its per-episode counts: per phase its steps, per camera each
    body's visible fraction and mean area (pooled over the episodes' steps), and ``headroom``."""
    frame = float(size * size)
    table = {}
    for p in phases:
        eps = [ep[p] for ep in per_episode if ep[p]["steps"] > 0]
        steps = sum(e["steps"] for e in eps)
        if steps == 0:
            continue
        table[p] = {"steps": steps}
        for c in cameras:
            seen = sum(e["seen"][c] for e in eps) / steps
            area = sum(e["area"][c] for e in eps) / steps / frame
            table[p][c] = {
                f"{b}_{k}": round(float(v[i]), 4)
                for i, b in enumerate(bodies)
                for k, v in (("visible", seen), ("pixels", area))
            }
        # (E, C, B): each episode's fraction of this phase's steps with the body visible, per camera
        frac = np.array([[e["seen"][c] / e["steps"] for c in cameras] for e in eps])
        fixed = frac.mean(axis=0)  # (C, B)
        table[p]["headroom"] = {
            b: {
                "fixed": {c: round(float(fixed[j, i]), 4) for j, c in enumerate(cameras)},
                "best_fixed": round(float(fixed[:, i].max()), 4),
                "best_fixed_camera": cameras[int(fixed[:, i].argmax())],
                "per_episode_best": round(float(frac[:, :, i].max(axis=1).mean()), 4),
                "episodes_seen": {
                    c: round(float((frac[:, j, i] >= 0.5).mean()), 4) for j, c in enumerate(cameras)
                },
                "episodes": len(eps),
            }
            for i, b in enumerate(bodies)
        }
    return table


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
    ap.add_argument(
        "--tasks",
        default=",".join(t for t in BODIES if not t.startswith("peek_")),
        help="comma-separated task ids, or 'suite' for the view-choice suite, one file each",
    )
    ap.add_argument("--cameras", help="comma-separated (default: every camera of each task)")
    ap.add_argument("--bodies", help="object,goal body names (default: known per task)")
    ap.add_argument("--episodes", type=int, default=10, help="held-out expert episodes per task (10)")
    ap.add_argument("--size", type=int, default=64, help="frame size rendered (64, the tables' crop)")
    ap.add_argument("--min-pixels", type=int, default=4, help="pixels that count as visible (4)")
    ap.add_argument(
        "--out",
        default=str(RESULTS / "view_visibility.json"),
        help="the JSON written; with --tasks suite, the folder gets view_visibility_<task>.json",
    )
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.size < 8 or args.min_pixels < 1:
        raise SystemExit("--episodes and --min-pixels must be at least 1, --size at least 8")
    cameras = args.cameras.split(",") if args.cameras else None
    bodies = tuple(args.bodies.split(",")) if args.bodies else None
    cmd = "python -m bench view_visibility " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.tasks == "suite":
        from maeselect.sim.view_suite import SUITE

        folder = Path(args.out).parent if Path(args.out).suffix == ".json" else Path(args.out)
        runs = [([t], folder / f"view_visibility_{t}.json") for t in SUITE]
    else:
        runs = [(args.tasks.split(","), Path(args.out))]
    for tasks, out in runs:
        results = {
            "command": cmd.strip(),
            "size": args.size,
            "min_pixels": args.min_pixels,
            "heldout_seed": HELDOUT_SEED,
            "tasks": {},
        }
        for t in tasks:
            results["tasks"][t] = measure(t, cameras, args.episodes, args.size, args.min_pixels, bodies)
            write_json(out, results)  # after every task, so a cut-off run keeps what it measured
        plot(results, out.with_suffix(".png"))
        report(results)
        print(f"wrote {out}")
    return 0


def report(results: dict) -> None:
    """Print, per task and phase, each camera's visible fraction of the object and the goal, and the
    headroom of choosing the camera per episode."""
    for t, r in results["tasks"].items():
        for p, row in r["phases"].items():
            for b in r["bodies"]:
                vis = "  ".join(f"{c} {row[c][f'{b}_visible']:.2f}" for c in r["cameras"])
                h = row["headroom"][b]
                best = f"best fixed {h['best_fixed']:.2f} ({h['best_fixed_camera']})"
                print(
                    f"{t:24s} {p:8s} ({row['steps']:4d} steps) {b:9s} visible: {vis} | {best}, "
                    f"per episode best {h['per_episode_best']:.2f}"
                )


if __name__ == "__main__":
    raise SystemExit(main())
