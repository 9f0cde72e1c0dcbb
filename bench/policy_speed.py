"""Training and inference speed of the policies, at the CPU size and at the paper size.

For Diffusion Policy, MAE-Diffusion and MAE-Select (diffusion decoder), built from the real
experiment configs (``configs/box_in_bin_<method>.yaml``, paper size; the same plus
``configs/cpu.yaml``, CPU size), it measures:

- training samples/s: forward + backward + optimiser step of ``PolicyModule.losses`` on batches of
  chunk pairs (MAE-Select in stage two, so the selector and both chunks run);
- inference latency per chunk (median and 95th percentile): ``PolicyModule.act`` on one
  observation, as the closed loop calls it once per chunk.

Results go to ``bench/results/policy_speed.json``; the figures are in the README.

    .venv/bin/python -m bench policy_speed                      # CPU: both sizes (paper size briefly)
    .venv/bin/python -m bench policy_speed --device cuda --batch 32   # on a GPU
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch

from bench.fit import NO_LOGGER, fit_args
from bench.jsonio import atomic_json
from bench.paths import RESULTS

METHODS = ["dp", "mae_diffusion", "mae_select"]
PAPER_MVMAE = (
    "--model.init_args.mvmae={patch_size: 16, embed_dim: 512, depth: 12, num_heads: 8, "
    "decoder_embed_dim: 512, decoder_depth: 8, decoder_num_heads: 8}"
)
"""The paper's MV-MAE, freshly initialised (no pretraining file at hand)."""


def build(method: str, cpu: bool, extra: Sequence[str] = ()):
    """The model and data hparams of ``configs/box_in_bin_<method>.yaml`` at the CPU (``cpu``) or paper
    size; ``extra``: further CLI overrides (``--model.init_args.freeze_mae=true``), applied last."""
    from maeselect.train import build_cli

    paper_mae = [PAPER_MVMAE] if not cpu and method.startswith("mae") else []
    args = fit_args(
        [f"configs/box_in_bin_{method}.yaml", *(["configs/cpu.yaml"] if cpu else [])],
        logger=NO_LOGGER,
        mae_ckpt="null",
        extra=[*paper_mae, *extra],
    )
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore")
        c = build_cli(args, run=False)
    return c.model, c.datamodule.hparams


def batch_for(model, b: int, device) -> dict:
    v, s, a = len(model.cameras), model.hparams.state_dim, model.hparams.action_dim
    t, h = model.hparams.chunk_size, model.hparams.image_size
    g = torch.Generator().manual_seed(0)
    out = {}
    for prefix in ("", "next_"):
        out[prefix + "images"] = torch.randint(0, 256, (b, v, 3, h, h), generator=g, dtype=torch.uint8)
        out[prefix + "qpos"] = torch.rand(b, s, generator=g)
        out[prefix + "actions"] = torch.rand(b, t, a, generator=g)
        out[prefix + "is_pad"] = torch.zeros(b, t, dtype=torch.bool)
    out["episode"], out["t"] = torch.arange(b), torch.zeros(b, dtype=torch.long)
    return {k: x.to(device) for k, x in out.items()}


def stats_for(model) -> dict:
    s, a = model.hparams.state_dim, model.hparams.action_dim
    return {
        k: {"mean": [0.5] * d, "std": [0.3] * d, "min": [0.0] * d, "max": [1.0] * d}
        for k, d in (("qpos", s), ("action", a))
    }


def sync(device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


@dataclass
class _Bench:
    """One measured model: its optimiser, a fixed batch, and the step and chunk times collected."""

    method: str
    extra: tuple[str, ...]
    label: str
    model: torch.nn.Module
    opt: torch.optim.Optimizer
    x: dict
    steps: list[float] = field(default_factory=list)
    latency: list[float] = field(default_factory=list)


def _prepare(method: str, cpu: bool, batch: int, device, extra: Sequence[str], label: str | None) -> _Bench:
    model, _ = build(method, cpu, extra)
    model.normalizer.load_stats(stats_for(model))
    model.to(device)
    if model.selecting:
        model.set_stage(2)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    return _Bench(method, tuple(extra), label or method, model, opt, batch_for(model, batch, device))


def _train_step(b: _Bench, device) -> float:
    b.model.train()
    sync(device)
    t0 = time.perf_counter()
    loss = b.model.losses(b.x)["total"]
    b.opt.zero_grad(set_to_none=True)
    loss.backward()
    b.opt.step()
    sync(device)
    return time.perf_counter() - t0


def _chunk_latency(b: _Bench, device) -> float:
    """One ``act`` call on one observation, as the closed loop makes once per chunk."""
    model = b.model.eval()
    b1 = {k: v[:1] for k, v in b.x.items()}
    ids = (
        model.view_ids.expand(1, -1)
        if not model.selecting
        else torch.zeros(1, 1, dtype=torch.long, device=device)
    )
    views = b1["images"][:, ids[0]].float() / 255
    qpos = model.normalizer.normalize("qpos", b1["qpos"])
    sync(device)
    t0 = time.perf_counter()
    model.act(views, ids, qpos)
    sync(device)
    return time.perf_counter() - t0


def measure_side_by_side(
    entries: Sequence[tuple[str, Sequence[str], str | None]],
    cpu: bool,
    batch: int,
    steps: int,
    latency_reps: int,
    device,
) -> list[dict]:
    """Training samples/s and per-chunk latency of each ``(method, extra overrides, label)``.

    The entries take turns, one training step (or one chunk) each per round, so a change of the
    machine's load during the run falls on all of them alike and their ratios hold; a first round
    warms each up (allocations, cuDNN autotune) and is not counted."""
    benches = [_prepare(m, cpu, batch, device, extra, label) for m, extra, label in entries]
    for i in range(steps + 1):
        for b in benches:
            t = _train_step(b, device)
            if i:
                b.steps.append(t)
    for i in range(latency_reps + 1):
        for b in benches:
            t = _chunk_latency(b, device)
            if i:
                b.latency.append(t)
    return [_row(b, cpu, batch, device) for b in benches]


def measure(
    method: str,
    cpu: bool,
    batch: int,
    steps: int,
    latency_reps: int,
    device,
    extra: Sequence[str] = (),
    label: str | None = None,
) -> dict:
    """Training samples/s and per-chunk latency of ``method`` alone (``extra``: CLI overrides;
    ``label``: the row's name, default ``method``)."""
    return measure_side_by_side([(method, extra, label)], cpu, batch, steps, latency_reps, device)[0]


def _row(b: _Bench, cpu: bool, batch: int, device) -> dict:
    lat = sorted(b.latency)
    model = b.model
    return {
        "method": b.label,
        "config": b.method,
        "overrides": list(b.extra),
        "size": "cpu" if cpu else "paper",
        "image_size": int(model.hparams.image_size),
        "chunk_size": int(model.hparams.chunk_size),
        "params_m": round(sum(p.numel() for p in model.parameters()) / 1e6, 2),
        "batch": batch,
        "train_samples_per_s": round(batch * len(b.steps) / sum(b.steps), 2),
        "latency_ms_median": round(1000 * statistics.median(lat), 1),
        "latency_ms_p95": round(1000 * lat[min(len(lat) - 1, int(0.95 * len(lat)))], 1),
        "peak_mem_mb": round(torch.cuda.max_memory_allocated() / 2**20) if device.type == "cuda" else None,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--batch", type=int, default=32, help="batch at the CPU size (and paper size on a GPU)")
    p.add_argument(
        "--paper-batch-cpu", type=int, default=4, help="paper-size batch on a CPU (32 takes minutes)"
    )
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--latency-reps", type=int, default=20)
    p.add_argument("--sizes", default="cpu,paper")
    p.add_argument("--out", default=str(RESULTS / "policy_speed.json"))
    args = p.parse_args(argv)
    device = torch.device(args.device)
    if device.type == "cpu":
        torch.set_num_threads(os.cpu_count() or 1)
    rows = []
    for size in args.sizes.split(","):
        for method in METHODS:
            cpu = size == "cpu"
            batch = args.batch if cpu or device.type == "cuda" else args.paper_batch_cpu
            steps = args.steps if cpu or device.type == "cuda" else 2
            reps = args.latency_reps if cpu or device.type == "cuda" else 3
            row = measure(method, cpu, batch, steps, reps, device)
            print(json.dumps(row), flush=True)
            rows.append(row)
    out = {
        "device": torch.cuda.get_device_name(0)
        if device.type == "cuda"
        else f"cpu x{torch.get_num_threads()}",
        "platform": platform.platform(),
        "torch": torch.__version__,
        "command": "python -m bench policy_speed " + " ".join(argv if argv is not None else sys.argv[1:]),
        "rows": rows,
    }
    path = Path(args.out)
    atomic_json(path, out, indent=2)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
