"""Training samples/s of OUR ACT and Diffusion Policy rows, measured the way lerobot-train reports
its own (seconds from one optimizer step's end to the next: data loading + forward + backward +
step), so both can be read side by side while a peer run trains on the same cores. It also
reports CPU seconds a step (this process's CPU time), which a busy machine does not inflate.

Each row is the real Lightning fit of bench/reproduce.py's command for that row (the task's
experiment config + configs/cpu.yaml + the CPU size of bench/repro_cpu.yaml, one camera), cut to
``--steps`` optimizer steps without validation or checkpoints. Run with our venv:

    OMP_NUM_THREADS=1 .venv/bin/python bench/peers/lerobot/ours_speed.py \\
        --data repro/peers/phone_on_base/data --task phone_on_base --view front --steps 40

Prints one JSON line per row and, with ``--json``, merges them into that file under ``ours_speed``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import lightning as L

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

WARMUP = 5  # steps left out: allocations, the first batches of the RAM cache


class StepTimer(L.Callback):
    """Wall and CPU (this process, all threads) clock at the end of every optimizer step."""

    def __init__(self) -> None:
        self.ends: list[tuple[float, float]] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.ends.append((time.perf_counter(), time.process_time()))


def row_args(method: str, task: str, view: str, data: str, steps: int, work: str) -> list[str]:
    """bench/reproduce.py's command of row ``<method>_<view>`` (CPU size), cut to ``steps``."""
    args = [
        "--config",
        str(ROOT / "configs" / f"{task}_{method}.yaml"),
        "--config",
        str(ROOT / "configs" / "cpu.yaml"),
        "--trainer.max_epochs=10",
        "--trainer.limit_train_batches=null",
        "--trainer.limit_val_batches=0",
        f"--trainer.max_steps={steps}",
        "--trainer.logger=false",
        "--trainer.enable_checkpointing=false",
        "--trainer.enable_progress_bar=false",
        "--trainer.callbacks=[]",
        f"--trainer.default_root_dir={work}",
        "--data.init_args.image_size=72",
        "--data.init_args.crop_size=64",
        "--data.init_args.random_crop=false",
        "--data.init_args.chunk_size=20",
        "--data.init_args.batch_size=32",
        "--data.init_args.num_workers=0",
        f"--data.init_args.data_dir={data}",
        "--data.init_args.episodes=50",
        f"--model.init_args.views=[{view}]",
        '--model.init_args.resnet={"out_dim": 64, "spatial": "tokens", "stages": 2}',
    ]
    if method == "dp":
        args += [
            "--model.init_args.decoder.init_args.prediction_type=sample",
            "--model.init_args.decoder.init_args.dropout=0.0",
        ]
    return args


def measure(method: str, task: str, view: str, data: str, steps: int) -> dict:
    from maeselect.train import build_cli

    with tempfile.TemporaryDirectory() as work, warnings.catch_warnings():
        warnings.filterwarnings("ignore")
        c = build_cli(row_args(method, task, view, data, steps, work), run=False)
        timer = StepTimer()
        c.trainer.callbacks.append(timer)
        c.trainer.fit(c.model, c.datamodule)
    (w0, c0), (w1, c1) = timer.ends[WARMUP], timer.ends[-1]
    n = len(timer.ends) - 1 - WARMUP
    batch = 32
    return {
        "row": f"{method}_{view}",
        "steps_timed": n,
        "samples_per_s": round(batch * n / (w1 - w0), 2),
        "step_s": round((w1 - w0) / n, 3),
        "cpu_s_per_step": round((c1 - c0) / n, 3),
        "samples_per_cpu_s": round(batch * n / (c1 - c0), 2),
        "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True)
    p.add_argument("--task", default="phone_on_base")
    p.add_argument("--view", default="front")
    p.add_argument("--rows", default="act,dp")
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--json", default=None, help="merge into this results file under 'ours_speed'")
    a = p.parse_args(argv)
    for method in a.rows.split(","):
        r = measure(method, a.task, a.view, a.data, a.steps)
        print(json.dumps(r), flush=True)
        if a.json:
            path = Path(a.json)
            doc = json.loads(path.read_text()) if path.exists() else {}
            doc.setdefault("ours_speed", {})[r["row"]] = r
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_text(json.dumps(doc, indent=1) + "\n")
            tmp.replace(path)


if __name__ == "__main__":
    main()
