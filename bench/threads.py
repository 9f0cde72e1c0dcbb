"""Threads or processes: one training run on 2 threads against two runs on 1 thread each at once.

For MAE-Diffusion and DP (``bench/reproduce.py``'s rows at the CPU size, on both cameras), each
configuration trains a fixed number of steps in real ``trainer.fit`` runs, in fresh processes:

- ``1x2``: one run, ``OMP_NUM_THREADS=2``;
- ``2x1``: two runs at the same time, ``OMP_NUM_THREADS=1`` each (their samples/s summed).

The two alternate (``1x2, 2x1, 1x2, 2x1``) so that a change of the machine's load falls on both.
More summed samples/s means more finished rows per hour, since ``bench/reproduce.py`` trains rows of a
table side by side (``jobs`` in ``bench/repro_cpu.yaml``). Results: ``bench/results/threads.json``.

    .venv/bin/python bench/threads.py          # about 6 minutes
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import cpu_rows  # noqa: E402
import reproduce  # noqa: E402


def child(method: str, data: Path, work: Path, steps: int, warmup: int) -> dict:
    """One training run in this process (threads from OMP_NUM_THREADS): its samples/s as JSON."""
    import torch

    cli = cpu_rows.build(cpu_rows.fit_args(cpu_rows.BY_KEY[method], data, work, steps))
    timer = cpu_rows.step_timer()
    cli.trainer.callbacks.append(timer)
    cpu_rows.fit(cli)
    batch = int(cli.datamodule.hparams.batch_size)
    return {"threads": torch.get_num_threads(), "samples_per_s": round(timer.samples_per_s(batch, warmup), 2)}


def run_config(
    method: str, procs: int, threads: int, data: Path, work: Path, steps: int, warmup: int
) -> dict:
    cmds = [
        [
            sys.executable,
            __file__,
            "--child",
            method,
            "--data",
            str(data),
            "--work",
            str(work / f"p{i}"),
            "--steps",
            str(steps),
            "--warmup",
            str(warmup),
        ]
        for i in range(procs)
    ]
    t0 = time.perf_counter()
    running = [
        subprocess.Popen(
            c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=reproduce.child_env(threads)
        )
        for c in cmds
    ]
    results = []
    for proc in running:
        out, err = proc.communicate()
        if proc.returncode:
            raise RuntimeError(f"bench/threads.py child failed ({proc.returncode}):\n{err[-3000:]}")
        results.append(json.loads(out.strip().splitlines()[-1]))
    return {
        "method": method,
        "config": f"{procs}x{threads}",
        "per_process_samples_per_s": [r["samples_per_s"] for r in results],
        "samples_per_s": round(sum(r["samples_per_s"] for r in results), 2),
        "wall_s": round(time.perf_counter() - t0, 1),
        "loadavg_1min": round(os.getloadavg()[0], 2),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--methods", default="mae_diffusion,dp")
    p.add_argument("--steps", type=int, default=12, help="training steps per run, warm-up included")
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--repeats", type=int, default=2, help="alternations of 1x2 and 2x1 per method")
    p.add_argument("--data", default=None, help="demonstrations to reuse (default: collect 4 fresh ones)")
    p.add_argument("--work", default=None, help=argparse.SUPPRESS)
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "threads.json"))
    args = p.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, Path(args.data), Path(args.work), args.steps, args.warmup)))
        return 0
    bad = [m for m in args.methods.split(",") if m not in cpu_rows.BY_KEY]
    if bad:
        p.error(f"--methods {bad}: choose from {', '.join(cpu_rows.BY_KEY)}")
    load_before = os.getloadavg()
    rows, summary = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(args.data) if args.data else cpu_rows.collect_demos(Path(tmp) / "data")
        for method in args.methods.split(","):
            for _ in range(args.repeats):
                for procs, threads in ((1, 2), (2, 1)):
                    rows.append(
                        run_config(method, procs, threads, data, Path(tmp) / method, args.steps, args.warmup)
                    )
                    print(json.dumps(rows[-1]), flush=True)
            one = statistics.median(
                r["samples_per_s"] for r in rows if r["method"] == method and r["config"] == "1x2"
            )
            two = statistics.median(
                r["samples_per_s"] for r in rows if r["method"] == method and r["config"] == "2x1"
            )
            summary[method] = {
                "1x2_samples_per_s": round(one, 2),
                "2x1_samples_per_s": round(two, 2),
                "2x1_over_1x2": round(two / one, 3),
                "better": "2x1" if two > one else "1x2",
            }
    out = {
        "command": "python bench/threads.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "loadavg_before": [round(x, 2) for x in load_before],
        "loadavg_after": [round(x, 2) for x in os.getloadavg()],
        "note": "samples/s of 2x1 is the sum of the two runs'; medians over the repeats",
        "summary": summary,
        "rows": rows,
    }
    path = cpu_rows.write_json(args.out, out)
    print(json.dumps(summary, indent=2))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
