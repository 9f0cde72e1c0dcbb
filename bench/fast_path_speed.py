"""MAE-Select's training speed on the paper's path against the frozen-MV-MAE paths, side by side.

Every variant is built from ``configs/box_in_bin_mae_select.yaml`` + ``configs/cpu.yaml`` at the
size of the CPU tables (chunk 20, batch 32, the repro selector, no decoder dropout) and trained on
the same batch, one step of each in turn, so that a loaded machine slows all of them alike. The
batch repeats: on the cached path its contexts come from the cache after the first step, the
steady state after one epoch. Writes ``bench/results/fast_path_speed.json``.

    .venv/bin/python bench/fast_path_speed.py          # about a minute, one thread
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from policy_speed import batch_for, build, stats_for  # noqa: E402

from maeselect.eval.report import write_json  # noqa: E402

SIZE = [
    "--data.init_args.chunk_size=20",
    "--data.init_args.batch_size=32",
    "--model.init_args.selector.init_args.hidden=64",
    "--model.init_args.decoder.init_args.dropout=0.0",
]
FROZEN = ["--model.init_args.freeze_mae=true"]
CACHED = [*FROZEN, "--model.init_args.context_cache=true"]
CONTEXT = ["--model.init_args.objective_args={space: context}"]
VARIANTS = {
    "paper": [],
    "frozen, context-space straight-through": [*FROZEN, *CONTEXT],
    "frozen + cached, context-space straight-through": [*CACHED, *CONTEXT],
    "frozen + cached, counterfactual": [*CACHED, "--model.init_args.objective=counterfactual"],
}


def main(steps: int = 8, batch: int = 32) -> dict:
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    runs = {}
    for name, extra in VARIANTS.items():
        model, _ = build("mae_select", True, SIZE + extra)
        model.normalizer.load_stats(stats_for(model))
        model.set_stage(2)
        model.train()
        opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
        runs[name] = (model, opt, batch_for(model, batch, torch.device("cpu")), [])
    for _ in range(steps + 1):
        for model, opt, x, times in runs.values():
            t0 = time.perf_counter()
            loss = model.losses(x)["total"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            model.ema.update(model.networks())
            times.append(time.perf_counter() - t0)
    rows = {}
    for name, (_, _, _, times) in runs.items():
        med = sorted(times[1:])[len(times[1:]) // 2]  # the first step warms up (and fills the cache)
        rows[name] = {"median_step_ms": round(1000 * med, 1), "samples_per_s": round(batch / med, 1)}
    base = rows["paper"]["samples_per_s"]
    for r in rows.values():
        r["over_paper"] = round(r["samples_per_s"] / base, 2)
    return {
        "command": "python bench/fast_path_speed.py",
        "threads": torch.get_num_threads(),
        "loadavg": os.getloadavg(),
        "steps": steps,
        "rows": rows,
    }


if __name__ == "__main__":
    out = main()
    path = ROOT / "bench" / "results" / "fast_path_speed.json"
    write_json(path, out)
    for name, r in out["rows"].items():
        print(f"{name:50s} {r['samples_per_s']:7.1f} samples/s  {r['over_paper']:.2f}x")
    print(f"wrote {path}")
