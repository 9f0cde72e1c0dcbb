"""Success rate of every task's scripted expert, replayed in joint space, over 50 seeds.

The same replay `collect` records: ``task.reset(seed)``, then ``task.expert_actions(seed)`` step by
step; an episode succeeds when ``task.success()`` holds at any step. No rendering. On the tasks of
the view-choice suite it also replays the expert as a camera on the wrong side of the divider would
plan it (see ``measure``): the bound a fixed camera cannot beat there. Writes
``bench/results/expert_success.json``; the table is in the README.

    .venv/bin/python -m bench expert_success                 # all registered tasks, seeds 0..49
    .venv/bin/python -m bench expert_success --tasks insertion --seeds 200
    .venv/bin/python -m bench expert_success --tasks suite --first-seed 100000 \
        --out bench/results/expert_success_view_suite.json        # the view-choice suite, held-out seeds

``--tasks suite`` names the tasks of the view-choice suite (``maeselect.sim.view_suite``); the
default leaves them out, so ``expert_success.json`` keeps the tasks it was measured on.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tqdm import tqdm

from bench.paths import ROOT
from maeselect.eval.report import write_json
from maeselect.sim.registry import TASKS, make  # noqa: E402
from maeselect.sim.view_suite import SUITE  # noqa: E402


def replay(task, seed: int, plan) -> tuple[bool, int]:
    """Replay the joint plan ``plan`` from the reset of ``seed``: (success at any step, best stage)."""
    task.reset(seed)
    best, success = 0, False
    for action in plan:
        r = task.step(action)
        best, success = max(best, int(r.reward)), success or r.success
    return success, best


def measure(task_id: str, seeds: range) -> dict:
    """The expert's success and stages on ``seeds``. On a view-choice suite task, also what a camera
    on the wrong side of the divider gets: the expert replanned for the middle of the hidden object's
    region (``blind_actions``), and per side the bound of a camera fixed on it (the expert where the
    hidden object is on its side, the blind replay elsewhere)."""
    task = make(task_id)
    suite = hasattr(task, "blind_actions")
    results = []
    t0 = time.perf_counter()
    for seed in tqdm(seeds, desc=task_id, unit="ep", leave=False):
        success, best = replay(task, seed, task.expert_actions(seed))
        row = {"seed": seed, "success": success, "max_reward": best}
        if suite:
            task.reset(seed)
            row["side"] = task.hidden_side()
            row["blind_success"] = replay(task, seed, task.blind_actions(seed))[0]
        results.append(row)
    n = len(results)
    out = {
        "episodes": n,
        "successes": sum(r["success"] for r in results),
        "success_rate": sum(r["success"] for r in results) / n,
        "stage_fractions": {
            name: sum(r["max_reward"] >= i + 1 for r in results) / n
            for i, name in enumerate(task.reward_stages)
        },
        "failed_seeds": [r["seed"] for r in results if not r["success"]],
        "seconds_per_episode": round((time.perf_counter() - t0) / n, 3),
    }
    if suite:
        out["blind_success_rate"] = sum(r["blind_success"] for r in results) / n
        out["hidden_left"] = sum(r["side"] == "left" for r in results) / n
        out["fixed_camera_bound"] = {
            side: sum(r["success"] if r["side"] == side else r["blind_success"] for r in results) / n
            for side in ("left", "right")
        }
    task.close()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--tasks",
        default=",".join(t for t in TASKS if t not in SUITE),
        help="comma-separated task ids, or 'suite' for the view-choice suite",
    )
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "expert_success.json"))
    args = p.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    out = {
        "command": "python -m bench expert_success " + " ".join(sys.argv[1:] if argv is None else argv),
        "seeds": [seeds.start, seeds.stop - 1],
        "tasks": {},
    }
    tasks = list(SUITE) if args.tasks == "suite" else args.tasks.split(",")
    for task_id in tasks:
        out["tasks"][task_id] = row = measure(task_id, seeds)
        extra = ""
        if "blind_success_rate" in row:
            bound = ", ".join(f"{k} {v:.2f}" for k, v in row["fixed_camera_bound"].items())
            extra = f"; blind {row['blind_success_rate']:.2f}, a camera fixed on a side at most {bound}"
        took = f"{row['seconds_per_episode']} s/episode"
        print(f"{task_id:>24}: {row['successes']}/{row['episodes']} ({took}){extra}")
    path = Path(args.out)
    write_json(path, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
