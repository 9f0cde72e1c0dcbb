"""Where a training step's time goes, per method, at the CPU size: bench/results/profile.json.

Each of DP, MAE-Diffusion, MAE-Select (stage two: selector and both chunks), ACT and MAE-ACT is
built as ``bench/reproduce.py`` builds its row (the ``both`` camera rows for the fixed-view methods:
64 px crops, chunk 20, batch 32, the CPU MV-MAE, freshly initialised) and trained by a real
Lightning ``trainer.fit`` on a few freshly collected demonstrations, under ``torch.profiler``.

The step is split by labelled ranges (Lightning's own hook names, through a small profiler that
turns them into ``record_function`` ranges, and labels put on the model's parts from outside):

- ``data``: the loader's ``next`` and the batch transfer;
- ``encoder fwd`` / ``encoder bwd``: the observation encoder giving C_t (the MV-MAE for the MAE
  methods, the ResNet for DP and ACT);
- ``L_MAE``: the MV-MAE's masked reconstruction pass (forward and backward);
- ``decoder`` / ``selector``: the action decoder's loss, the selector with its straight-through choice
  (forward and backward);
- ``optimizer``: AdamW, gradient clipping, ``zero_grad`` and the LR schedule; ``EMA``: the weight
  average after each step; ``other``: the rest (normalisation, logging, Lightning's loop).

Backward time is given to the part whose forward op made each autograd node (profiler sequence
numbers). The figures are shares of a step, which survive the machine's load better than times; the
load average is recorded with them. Runs on 2 threads in about 2 minutes.

    .venv/bin/python -m bench train_profile
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import lightning as L
import torch
from lightning.pytorch.profilers import Profiler
from torch.profiler import ProfilerActivity, profile, record_function

from bench import cpu_rows
from bench.jsonio import atomic_json
from bench.paths import RESULTS

PARTS = ("data", "encoder_fwd", "encoder_bwd", "l_mae", "decoder", "selector", "optimizer", "ema", "other")
HEADERS = {
    "data": "data",
    "encoder_fwd": "encoder fwd",
    "encoder_bwd": "encoder bwd",
    "l_mae": "L_MAE",
    "decoder": "decoder",
    "selector": "selector",
    "optimizer": "optimizer",
    "ema": "EMA",
    "other": "other",
}
# Lightning hook names (its profiler actions) -> part. Matched on the name's end, past the class name.
LIGHTNING_PARTS = {
    "train_dataloader_next": "data",
    ".batch_to_device": "data",
    ".optimizer_step": "optimizer",
    ".optimizer_zero_grad": "optimizer",
    ".lr_scheduler_step": "optimizer",
    ".configure_gradient_clipping": "optimizer",
    "PolicyModule.on_train_batch_end": "ema",
    ".training_step": "other",
    ".backward": "other",
}
PREFIX = "maeselect::"  # the labels put on ranges here
STEP_END = PREFIX + "step_end"


class LabelProfiler(Profiler):
    """Opens a ``record_function`` range for each Lightning action that names a part."""

    def __init__(self) -> None:
        super().__init__()
        self._open: dict[str, list] = {}

    def start(self, action_name: str) -> None:
        part = lightning_part(action_name)
        if part is not None:
            rf = record_function(PREFIX + "pl:" + action_name)
            rf.__enter__()
            self._open.setdefault(action_name, []).append(rf)

    def stop(self, action_name: str) -> None:
        stack = self._open.get(action_name)
        if stack:
            stack.pop().__exit__(None, None, None)

    def summary(self) -> str:
        return ""


def lightning_part(action_name: str) -> str | None:
    for end, part in LIGHTNING_PARTS.items():
        if action_name.endswith(end):
            return part
    return None


class StepMarks(L.Callback):
    """Marks the end of each training step, so the profile window can drop the warm-up steps."""

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        with record_function(STEP_END):
            pass


def labelled(fn, label: str):
    def call(*args, **kwargs):
        with record_function(PREFIX + label):
            return fn(*args, **kwargs)

    return call


@contextlib.contextmanager
def part_labels(model):
    """Labels the model's parts from outside (nothing in the model changes what it computes)."""
    import maeselect.policy_module as pm

    patched = [
        (model.observation, "forward", "encoder"),
        (model.observation, "mae_loss", "l_mae"),
        (model.decoder, "loss", "decoder"),
    ]
    if model.selector is not None:
        patched.append((model.selector, "forward", "selector"))
    saved_globals = {name: getattr(pm, name) for name in ("straight_through", "select_view")}
    for obj, name, label in patched:
        setattr(obj, name, labelled(getattr(obj, name), label))
    for name, fn in saved_globals.items():
        setattr(pm, name, labelled(fn, "selector"))
    try:
        yield
    finally:
        for obj, name, _ in patched:
            delattr(obj, name)  # back to the class's method
        for name, fn in saved_globals.items():
            setattr(pm, name, fn)


# ---------------------------------------------------------------------------------------- analysis
def self_times(ranges: list[tuple[float, float, str]]) -> dict[str, float]:
    """Exclusive time per label of properly nested ``(start, end, label)`` ranges (one thread)."""
    out: dict[str, float] = {}
    stack: list[list] = []  # [end, label, child time]
    for start, end, label in sorted(ranges, key=lambda r: (r[0], -r[1])):
        while stack and stack[-1][0] <= start:
            done = stack.pop()
            out[done[1]] = out.get(done[1], 0.0) + done[3] - done[2]
        if stack:
            end = min(end, stack[-1][0])  # a range is clipped to its parent's
            stack[-1][2] += end - start
        stack.append([end, label, 0.0, end - start])
    while stack:
        done = stack.pop()
        out[done[1]] = out.get(done[1], 0.0) + done[3] - done[2]
    return out


def attribute(events, steps: int) -> dict:
    """Per-part ms per step from a profile of ``>= steps + 1`` marked steps (the first ones warm up)."""
    main = [e for e in events if e.name == STEP_END]
    if len(main) < steps + 1:
        raise RuntimeError(f"profile holds {len(main)} step marks; expected at least {steps + 1}")
    thread = main[0].thread
    t0, t1 = main[-steps - 1].time_range.start, main[-1].time_range.start
    ev = [e for e in events if e.thread == thread and t0 <= e.time_range.start < t1]
    # Forward labels: which labelled part each op with an autograd sequence number ran in.
    parts = [e for e in ev if e.name.startswith(PREFIX) and ":pl:" not in e.name and e.name != STEP_END]
    parts.sort(key=lambda e: e.time_range.start)
    seq_part: dict[int, str] = {}
    for e in ev:
        if e.sequence_nr < 0 or e.name.startswith(("autograd::", PREFIX)):
            continue
        s = e.time_range.start
        inner = [p for p in parts if p.time_range.start <= s < p.time_range.end]
        if inner:
            seq_part.setdefault(e.sequence_nr, inner[-1].name[len(PREFIX) :])
    ranges: list[tuple[float, float, str]] = [(t0, t1, "other")]
    for e in ev:
        if e.name.startswith(PREFIX + "pl:"):
            ranges.append((e.time_range.start, e.time_range.end, lightning_part(e.name[len(PREFIX) + 3 :])))
        elif e in parts:
            ranges.append((e.time_range.start, e.time_range.end, e.name[len(PREFIX) :] + ":fwd"))
        elif e.name.startswith("autograd::engine::evaluate_function"):
            part = seq_part.get(e.sequence_nr)
            ranges.append((e.time_range.start, e.time_range.end, f"{part}:bwd" if part else "other"))
    us = self_times(ranges)
    ms: dict[str, float] = {}
    for label, t in us.items():
        ms[label] = ms.get(label, 0.0) + t / 1000 / steps
    detail = {k: round(v, 2) for k, v in sorted(ms.items())}
    part = {p: 0.0 for p in PARTS}
    for label, v in ms.items():
        base, _, way = label.partition(":")
        key = {"encoder": f"encoder_{way}"}.get(base, base)
        part[key if key in part else "other"] += v
    step_ms = (t1 - t0) / 1000 / steps
    # Attention kernels per step: whether every attention already runs as scaled_dot_product_attention.
    attention = {}
    for e in ev:
        if "scaled_dot_product" in e.name or e.name in ("aten::softmax", "aten::_softmax", "aten::baddbmm"):
            attention[e.name] = attention.get(e.name, 0) + 1
    return {
        "step_ms": round(step_ms, 1),
        "ms": {k: round(v, 2) for k, v in part.items()},
        "detail_ms": detail,
        "attention_ops_per_step": {k: round(v / steps, 1) for k, v in sorted(attention.items())},
    }


# --------------------------------------------------------------------------------------------- runs
def profile_method(method: cpu_rows.Method, data: Path, work: Path, warmup: int, steps: int) -> dict:
    cli = cpu_rows.build(cpu_rows.fit_args(method, data, work / method.key, warmup + steps + 1))
    cli.trainer.profiler = LabelProfiler()
    cli.trainer.callbacks.append(StepMarks())
    with part_labels(cli.model), profile(activities=[ProfilerActivity.CPU]) as prof:
        cpu_rows.fit(cli)
    row = attribute(prof.events(), steps)
    batch = int(cli.datamodule.hparams.batch_size)
    row.update(
        method=method.key,
        label=method.label,
        views=cli.model.views,
        batch=batch,
        chunk_size=int(cli.model.hparams.chunk_size),
        image_size=int(cli.model.hparams.image_size),
        params_m=round(sum(p.numel() for p in cli.model.parameters()) / 1e6, 2),
        samples_per_s_profiled=round(1000 * batch / row["step_ms"], 1),
        share={k: round(v / row["step_ms"], 3) for k, v in row["ms"].items()},
    )
    return row


def table_md(rows: list[dict]) -> str:
    head = ["method", *[HEADERS[p] for p in PARTS], "step ms", "samples/s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [f"{100 * r['share'][p]:.0f}%" if r["ms"][p] else "-" for p in PARTS]
        lines.append(
            f"| {r['label']} | "
            + " | ".join(cells)
            + f" | {r['step_ms']:.0f} | {r['samples_per_s_profiled']:.0f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--methods", default=",".join(m.key for m in cpu_rows.METHODS))
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--warmup", type=int, default=1, help="steps before the profiled ones (cache, allocator)")
    p.add_argument("--steps", type=int, default=3, help="profiled steps per method")
    p.add_argument("--episodes", type=int, default=4, help="demonstrations collected for the loader")
    p.add_argument("--out", default=str(RESULTS / "profile.json"))
    args = p.parse_args(argv)
    unknown = [m for m in args.methods.split(",") if m not in cpu_rows.BY_KEY]
    if unknown:
        p.error(f"--methods {unknown}: choose from {', '.join(cpu_rows.BY_KEY)}")
    cpu_rows.threads(args.threads)
    load_before = os.getloadavg()
    rows = []
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        data = cpu_rows.collect_demos(Path(tmp) / "data", args.episodes)
        for key in args.methods.split(","):
            row = profile_method(cpu_rows.BY_KEY[key], data, Path(tmp) / "work", args.warmup, args.steps)
            print(f"{row['label']}: {row['step_ms']:.0f} ms/step " + json.dumps(row["share"]), flush=True)
            rows.append(row)
    out = {
        "command": "python -m bench train_profile " + " ".join(sys.argv[1:] if argv is None else argv),
        "device": f"cpu, {torch.get_num_threads()} threads",
        "platform": platform.platform(),
        "torch": torch.__version__,
        "loadavg_before": [round(x, 2) for x in load_before],
        "loadavg_after": [round(x, 2) for x in os.getloadavg()],
        "wall_s": round(time.perf_counter() - t_start, 1),
        "note": "shares of a profiled training step; times are under torch.profiler and the load above",
        "parts": {p: HEADERS[p] for p in PARTS},
        "rows": rows,
        "table_md": table_md(rows),
    }
    path = atomic_json(args.out, out)
    print(out["table_md"])
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
