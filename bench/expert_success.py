"""Success rate of every task's scripted expert, replayed in joint space, over 50 seeds.

The same replay `collect` records: ``task.reset(seed)``, then ``task.expert_actions(seed)`` step by
step; an episode succeeds when ``task.success()`` holds at any step. No rendering. Writes
``bench/results/expert_success.json``; the table is in the README.

    .venv/bin/python bench/expert_success.py                 # all registered tasks, seeds 0..49
    .venv/bin/python bench/expert_success.py --tasks insertion --seeds 200
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from maeselect.eval.report import write_json  # noqa: E402
from maeselect.sim.registry import TASKS, make  # noqa: E402


def measure(task_id: str, seeds: range) -> dict:
    task = make(task_id)
    results = []
    t0 = time.perf_counter()
    for seed in tqdm(seeds, desc=task_id, unit="ep", leave=False):
        task.reset(seed)
        best, success = 0, False
        for action in task.expert_actions(seed):
            r = task.step(action)
            best, success = max(best, int(r.reward)), success or r.success
        results.append({"seed": seed, "success": success, "max_reward": best})
    n = len(results)
    return {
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", default=",".join(TASKS))
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "expert_success.json"))
    args = p.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    out = {
        "command": "python bench/expert_success.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "seeds": [seeds.start, seeds.stop - 1],
        "tasks": {},
    }
    for task_id in args.tasks.split(","):
        out["tasks"][task_id] = row = measure(task_id, seeds)
        print(f"{task_id:>24}: {row['successes']}/{row['episodes']} ({row['seconds_per_episode']} s/episode)")
    path = Path(args.out)
    write_json(path, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
