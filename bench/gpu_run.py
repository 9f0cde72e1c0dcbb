"""The two Python halves of ``bench/gpu.sh``: training speed per method, and the run's summary.

``speed``: for each of DP, MAE-Diffusion, MAE-Select (stage two), ACT and MAE-ACT, a real
``trainer.fit`` of ``configs/box_in_bin_<method>.yaml`` at the paper size (224 px crops of 240 px
frames, chunk 100, batch 32, the paper's MV-MAE freshly initialised) on a few freshly collected
demonstrations, with the given ``--trainer.precision`` and DataLoader workers (pinned memory on a
GPU); samples/s after the warm-up steps and peak GPU memory. ``--size tiny`` is the same at
``configs/cpu.yaml``'s size, for the CPU test of ``bench/gpu.sh --tiny``.

``summary``: one JSON of the whole ``gpu.sh`` call (``<out>/gpu.json``): the device, every step's exit
status and wall time, the speed rows, and the medium-size comparison of MAE-Select against the best
fixed view read from the ``bench/reproduce.py`` results it wrote.

    .venv/bin/python -m bench gpu_run speed --device cuda --precision bf16-mixed
    .venv/bin/python -m bench gpu_run speed --size tiny --device cpu --out /tmp/speed.json
    .venv/bin/python -m bench gpu_run summary --out bench/results/gpu
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from bench import cpu_rows
from bench.fit import fit_args
from bench.jsonio import atomic_json
from bench.paths import RESULTS
from bench.policy_speed import PAPER_MVMAE

TASK = "box_in_bin"
SIZES = {
    # size -> (frame size collected, overlay configs, extra overrides of an MV-MAE method)
    "paper": (240, (), (PAPER_MVMAE,)),
    "tiny": (72, ("configs/cpu.yaml",), ()),
}


def speed_args(method: cpu_rows.Method, size: str, data: Path, work: Path, a) -> list[str]:
    """``cli.py fit`` arguments of ``method`` at ``size``, timing ``a.warmup + a.steps + 1`` steps on
    ``a.device`` with ``a.workers`` loader workers and ``a.precision``."""
    _, overlays, mae_extra = SIZES[size]
    accelerator = "gpu" if a.device.startswith("cuda") else "cpu"
    return fit_args(
        [f"configs/{TASK}_{method.config}.yaml", *overlays],
        data_dir=data,
        mae_ckpt="null",
        extra=[
            "--data.init_args.episodes=null",
            f"--data.init_args.num_workers={a.workers}",
            *cpu_rows.timing_fit(a.warmup + a.steps + 1),
            f"--trainer.default_root_dir={work}",
            f"--trainer.accelerator={accelerator}",
            "--trainer.devices=1",
            f"--trainer.precision={a.precision}",
            *method.args,
            *(mae_extra if method.key.startswith("mae") else ()),
        ],
    )


def speed(a) -> int:
    import torch

    from maeselect.sim.collect import collect

    if a.device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit("gpu_run.py speed --device cuda: no CUDA device here")
    frame, _, _ = SIZES[a.size]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        collect(
            TASK,
            data,
            episodes=a.episodes,
            image_size=frame,
            seed=0,
            workers=a.collect_workers,
            progress=False,
        )
        for key in a.methods.split(","):
            method = cpu_rows.BY_KEY[key]
            cli = cpu_rows.build(speed_args(method, a.size, data, Path(tmp) / key, a))
            timer = cpu_rows.step_timer()
            cli.trainer.callbacks.append(timer)
            if torch.cuda.is_available():
                torch.cuda.reset_peak_memory_stats()
            cpu_rows.fit(cli)
            dm, model = cli.datamodule, cli.model
            batch = int(dm.hparams.batch_size)
            loader = dm.train_dataloader()
            rows.append(
                {
                    "method": key,
                    "label": method.label,
                    "size": a.size,
                    "image_size": int(model.hparams.image_size),
                    "chunk_size": int(model.hparams.chunk_size),
                    "batch": batch,
                    "params_m": round(sum(p.numel() for p in model.parameters()) / 1e6, 2),
                    "precision": str(cli.trainer.precision),
                    "num_workers": loader.num_workers,
                    "pin_memory": bool(loader.pin_memory),
                    "train_samples_per_s": round(timer.samples_per_s(batch, a.warmup), 2),
                    "peak_mem_mb": round(torch.cuda.max_memory_allocated() / 2**20)
                    if torch.cuda.is_available()
                    else None,
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    atomic_json(
        Path(a.out),
        {
            "command": "python -m bench gpu_run " + " ".join(sys.argv[1:]),
            "device": torch.cuda.get_device_name(0)
            if a.device.startswith("cuda")
            else f"cpu x{os.cpu_count()}",
            "torch": torch.__version__,
            "rows": rows,
        },
    )
    return 0


def medium(out: Path) -> dict | None:
    """MAE-Select against the best fixed view, from the reproduce.py results in ``out``."""
    found = sorted(out.glob("repro_*.json"))
    if not found:
        return None
    d = json.loads(found[0].read_text())
    rows = d.get("rows", {})
    select = rows.get("mae_select")
    fixed = {k: r for k, r in rows.items() if r.get("views") != "select" and len(r.get("views", [])) == 1}
    res: dict = {"task": d.get("task"), "results_file": found[0].name, "rows": sorted(rows)}
    if fixed:
        best_key = max(fixed, key=lambda k: fixed[k]["success_rate"])
        best = fixed[best_key]
        res["best_fixed_view"] = {
            "row": best_key,
            "views": best["views"],
            "success_rate": best["success_rate"],
            "ci95": best["ci95"],
        }
    if select:
        res["mae_select"] = {
            "success_rate": select["success_rate"],
            "ci95": select["ci95"],
            "view_counts": select["view_counts"]["overall"],
        }
    if fixed and select:
        res["mae_select_minus_best_fixed"] = round(select["success_rate"] - best["success_rate"], 3)
    res["train_wall_s"] = {k: r.get("train_wall_s") for k, r in rows.items()}
    return res


def summary(a) -> int:
    import torch

    out = Path(a.out)
    steps = []
    log = out / "steps.jsonl"
    if log.exists():
        steps = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    speed_file = out / "train_speed.json"
    result = {
        "device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else f"cpu x{os.cpu_count()}",
        "platform": platform.platform(),
        "torch": torch.__version__,
        "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
        "steps": steps,
        "all_steps_ok": bool(steps) and all(s["rc"] == 0 for s in steps),
        "wall_s": sum(s["wall_s"] for s in steps),
        "train_speed": json.loads(speed_file.read_text())["rows"] if speed_file.exists() else None,
        "medium": medium(out),
        "other_results": sorted(p.name for p in out.glob("*.json") if p.name not in ("gpu.json",)),
    }
    atomic_json(out / "gpu.json", result)
    print(json.dumps({k: result[k] for k in ("device", "all_steps_ok", "wall_s", "medium")}, indent=2))
    return 0 if result["all_steps_ok"] else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("speed", help="training samples/s per method through trainer.fit")
    s.add_argument("--size", choices=sorted(SIZES), default="paper")
    s.add_argument("--device", default="cuda")
    s.add_argument("--precision", default="bf16-mixed", help="Lightning's --trainer.precision")
    s.add_argument("--workers", type=int, default=4, help="DataLoader workers (pinned memory on a GPU)")
    s.add_argument("--methods", default=",".join(cpu_rows.BY_KEY))
    s.add_argument("--steps", type=int, default=20)
    s.add_argument("--warmup", type=int, default=5)
    s.add_argument("--episodes", type=int, default=4)
    s.add_argument("--collect-workers", type=int, default=4)
    s.add_argument("--out", default=str(RESULTS / "gpu" / "train_speed.json"))
    m = sub.add_parser("summary", help="gpu.json from the step log and results in --out")
    m.add_argument("--out", default=str(RESULTS / "gpu"))
    a = p.parse_args(argv)
    if a.cmd == "speed":
        bad = [x for x in a.methods.split(",") if x not in cpu_rows.BY_KEY]
        if bad:
            p.error(f"--methods {bad}: choose from {', '.join(cpu_rows.BY_KEY)}")
        return speed(a)
    return summary(a)


if __name__ == "__main__":
    sys.exit(main())
