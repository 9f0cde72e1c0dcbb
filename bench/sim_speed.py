"""Simulation speed: physics, rendering and collection rates of ``insertion`` and ``box_in_bin``.

    .venv/bin/python -m bench sim_speed            # full run (a few minutes on 2 cores)
    .venv/bin/python -m bench sim_speed --quick    # smoke run (fewer steps and episodes)

Writes ``bench/results/sim_speed.json`` and prints a Markdown table. Figures:

- ``physics_steps_per_s``: control steps (1/50 s, 10 MuJoCo steps each, reward included) per second
  replaying the expert with no rendering.
- ``render_steps_per_s``: the same with 1 or 2 cameras rendered every step at 96x96 and 224x224
  (shadows, reflections and anti-aliasing off, one reused camera per view).
- ``collection``: ``collect()`` episodes/min with 1 and 2 workers (wall time, including process start,
  expert planning and HDF5 writing) beside the raw rate of a bare physics-and-render loop of the same
  episodes in the same number of processes (plans precomputed, nothing recorded), and their ratio.
  The machine is often shared, so wall-clock rates move with the load: each collection figure is the
  best of two interleaved runs (one with --quick), and ``cpu_ratio`` (raw CPU seconds per episode over
  collection's, all processes and threads) is the load-independent efficiency.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import maeselect  # noqa: F401  (it sets MUJOCO_GL, which mujoco reads when imported)

# isort: split
import mujoco
import numpy as np
from tqdm import tqdm

from bench.jsonio import atomic_json
from bench.paths import RESULTS
from maeselect.sim import registry
from maeselect.sim.collect import collect

TASKS = ("insertion", "box_in_bin")
SIZES = (96, 224)
COLLECT_SIZE = 96
COLLECT_EPISODES = {"insertion": 6, "box_in_bin": 20}
"""Episodes collected per worker setting: enough that process start and task build are amortised."""


def _rate(task, plan: np.ndarray, cameras: tuple[str, ...], size: int, steps: int) -> float:
    """Control steps per second replaying ``plan[:steps]`` from reset, rendering ``cameras``."""
    task.reset(0, cameras, size)
    t0 = time.perf_counter()
    for a in plan[:steps]:
        task.step(a, cameras, size)
    return steps / (time.perf_counter() - t0)


def _cpu_seconds() -> float:
    """CPU time of this process and its reaped children, all threads (llvmpipe renders in threads)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _bare_loop(task_id: str, seeds: list[int], cameras: tuple[str, ...], size: int) -> tuple[float, float]:
    """(wall, CPU) seconds of a bare physics-and-render loop over ``seeds`` (built and planned before)."""
    task = registry.make(task_id)
    plans = [task.expert_actions(s) for s in seeds]
    task.reset(seeds[0], cameras, size)  # make the GL context outside the timing
    t0, c0 = time.perf_counter(), time.process_time()
    for seed, plan in zip(seeds, plans, strict=True):
        task.reset(seed, cameras, size)
        for a in plan:
            task.step(a, cameras, size)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    task.close()
    return seconds, cpu


def _raw(task_id: str, episodes: int, workers: int, cameras: tuple[str, ...], size: int
         ) -> tuple[float, float]:
    """Bare loop in ``workers`` spawned processes at once: (episodes/min, CPU seconds per episode)."""
    seeds = list(range(episodes))
    shards = [seeds[i::workers] for i in range(workers)]
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers) as pool:
        timed = pool.starmap(_bare_loop, [(task_id, s, cameras, size) for s in shards])
    return 60.0 * episodes / max(w for w, _ in timed), sum(c for _, c in timed) / episodes


def _collect(task_id: str, episodes: int, workers: int, size: int) -> tuple[float, float, float]:
    """collect() from scratch: (episodes/min, CPU seconds per episode, expert success rate)."""
    out = Path(tempfile.mkdtemp(prefix=f"sim_speed_{task_id}_"))
    try:
        t0, c0 = time.perf_counter(), _cpu_seconds()
        meta = collect(task_id, out, episodes, image_size=size, workers=workers, progress=False)
        seconds, cpu = time.perf_counter() - t0, _cpu_seconds() - c0
    finally:
        shutil.rmtree(out, ignore_errors=True)
    n = meta["num_episodes"]
    return 60.0 * n / seconds, cpu / n, meta["expert_success_rate"]


def bench_task(task_id: str, quick: bool, bar: tqdm) -> dict:
    task = registry.make(task_id)
    cams = tuple(task.default_cameras)
    plan = task.expert_actions(0)
    steps = 50 if quick else min(200, len(plan))
    res: dict = {"episode_len": int(task.episode_len), "cameras": list(cams),
                 "physics_steps_per_s": round(_rate(task, plan, (), 96, len(plan)), 1),
                 "render_steps_per_s": {}, "render_steps_timed": steps}
    bar.update(1)
    for size in SIZES:
        for n in (1, 2):
            res["render_steps_per_s"][f"{n}cam_{size}"] = round(_rate(task, plan, cams[:n], size, steps), 1)
            bar.update(1)
    task.close()
    episodes = 2 if quick else COLLECT_EPISODES.get(task_id, 6)
    res["collection"] = {"image_size": COLLECT_SIZE, "episodes": episodes}
    repeats = 1 if quick else 2
    res["collection"]["repeats"] = repeats
    for workers in (1, 2):
        # Interleaved and best-of-``repeats``: other jobs on a shared machine only ever slow a run down.
        runs, raws = [], []
        for _ in range(repeats):
            raws.append(_raw(task_id, episodes, workers, cams, COLLECT_SIZE))
            runs.append(_collect(task_id, episodes, workers, COLLECT_SIZE))
        bar.update(2)
        eps_min, cpu, rate = max(runs[i][0] for i in range(repeats)), min(r[1] for r in runs), runs[0][2]
        raw, raw_cpu = max(r[0] for r in raws), min(r[1] for r in raws)
        res["collection"][f"workers_{workers}"] = {
            "collect_eps_per_min": round(eps_min, 2), "raw_eps_per_min": round(raw, 2),
            "ratio": round(eps_min / raw, 3), "expert_success_rate": rate,
            "collect_cpu_s_per_episode": round(cpu, 2), "raw_cpu_s_per_episode": round(raw_cpu, 2),
            "cpu_ratio": round(raw_cpu / cpu, 3)}
    return res


def table(results: dict) -> str:
    lines = ["| task | physics steps/s | 1 cam 96 | 2 cams 96 | 1 cam 224 | 2 cams 224 | collect eps/min w1 "
             "(raw, ratio; CPU ratio) | collect eps/min w2 (raw, ratio; CPU ratio) |",
             "|---|---|---|---|---|---|---|---|"]
    for task_id, r in results["tasks"].items():
        rs, c = r["render_steps_per_s"], r["collection"]
        cells = []
        for w in (1, 2):
            cw = c[f"workers_{w}"]
            cells.append(f"{cw['collect_eps_per_min']:.1f} ({cw['raw_eps_per_min']:.1f}, {cw['ratio']:.2f}; "
                         f"CPU {cw['cpu_ratio']:.2f})")
        render = " | ".join(f"{rs[k]:.0f}" for k in ("1cam_96", "2cam_96", "1cam_224", "2cam_224"))
        lines.append(f"| {task_id} | {r['physics_steps_per_s']:.0f} | {render} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer steps and episodes (a smoke run)")
    p.add_argument("--out", default=str(RESULTS / "sim_speed.json"))
    p.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task ids")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    tasks = [t for t in args.tasks.split(",") if t]
    results = {
        "command": "python -m bench sim_speed" + (" --quick" if args.quick else ""),
        "machine": {"cpus": os.cpu_count(), "load_avg_before": [round(x, 2) for x in os.getloadavg()],
                    "python": platform.python_version(), "mujoco": mujoco.__version__,
                    "MUJOCO_GL": os.environ.get("MUJOCO_GL")},
        "notes": "steps are 50 Hz control steps; collect wall time includes process start, planning "
                 "and writing",
        "tasks": {},
    }
    with tqdm(total=len(tasks) * 9, desc="sim_speed", unit="item") as bar:
        for task_id in tasks:
            results["tasks"][task_id] = bench_task(task_id, args.quick, bar)
    results["machine"]["load_avg_after"] = [round(x, 2) for x in os.getloadavg()]
    out = Path(args.out)
    atomic_json(out, results, indent=2)
    print(table(results))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
