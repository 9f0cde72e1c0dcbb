"""Each candidate fast path against the default, side by side: bench/results/fast_paths.json.

For each method (default: DP and MAE-Select in stage two, built as ``bench/reproduce.py`` builds its
row at the CPU size) and each variant, two copies of the same model (same seed, same weights) train
on the same real batches of a few fresh demonstrations, one step each in turn (default, variant,
default, ...), so a change of the machine's load hits both alike. Each step is what Lightning runs:
``PolicyModule.losses``, backward, gradient clipping at 1.0, AdamW, EMA. Per row: samples/s of the
default and of the variant, their ratio (median of the per-pair ratios), and the largest relative
difference of the loss over the steps (both copies draw the same noise): near 0 means the variant
computes the same thing.

Variants (a variant that needs the model's code changed is measured here from outside and, if it
pays, described to the model's owner rather than made an option):

- ``channels_last``: the weights (and so the convolutions) in channels-last memory format;
- ``compile``: ``torch.compile`` (inductor, CPU) of the observation encoder and the decoder's network;
- ``bf16``: ``torch.autocast("cpu", torch.bfloat16)``, what ``--trainer.precision bf16-mixed`` does;
- ``adamw_foreach`` / ``adamw_fused``: AdamW's multi-tensor and fused CPU kernels.

``scaled_dot_product_attention`` is not a variant: a profiled step counts the attention kernels that
run, and the row says whether any attention is still written out by hand.

    .venv/bin/python bench/fast_paths.py                       # about 8 minutes on 2 busy cores
    .venv/bin/python bench/fast_paths.py --methods mae_select --variants bf16,adamw_fused
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import cpu_rows  # noqa: E402


@dataclass
class Setup:
    """How one copy trains: the model, AdamW keyword options, and a context around the forward."""

    model: torch.nn.Module
    adamw: dict
    forward_ctx: Callable[[], contextlib.AbstractContextManager]


def _channels_last(s: Setup) -> Setup:
    s.model.to(memory_format=torch.channels_last)
    return s


def _compile(s: Setup) -> Setup:
    s.model.observation.compile()
    net = getattr(s.model.decoder, "denoiser", None) or s.model.decoder
    net.compile()
    return s


def _bf16(s: Setup) -> Setup:
    s.forward_ctx = lambda: torch.autocast("cpu", dtype=torch.bfloat16)
    return s


def _adamw(**options) -> Callable[[Setup], Setup]:
    def apply(s: Setup) -> Setup:
        s.adamw = {**s.adamw, **options}
        return s

    return apply


VARIANTS: dict[str, Callable[[Setup], Setup]] = {
    "channels_last": _channels_last,
    "compile": _compile,
    "bf16": _bf16,
    "adamw_foreach": _adamw(foreach=True),
    "adamw_fused": _adamw(fused=True),
}


def cpu_flags() -> dict:
    """The bf16 instructions this CPU has (avx512_bf16, amx_bf16) and what oneDNN reports."""
    flags = set()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    return {
        "avx512_bf16": "avx512_bf16" in flags,
        "amx_bf16": "amx_bf16" in flags,
        "torch_mkldnn_bf16_supported": bool(torch.ops.mkldnn._is_mkldnn_bf16_supported()),
    }


def fresh(method: cpu_rows.Method, data: Path, work: Path, stats: dict) -> Setup:
    cli = cpu_rows.build(cpu_rows.fit_args(method, data, work, 1))
    model = cli.model
    model.normalizer.load_stats(stats)
    if model.selecting:
        model.set_stage(2)
    hp = model.hparams
    adamw = {"lr": hp.lr, "weight_decay": hp.weight_decay, "betas": tuple(hp.betas)}
    model.train()
    return Setup(model, adamw, contextlib.nullcontext)


def batches_of(method: cpu_rows.Method, data: Path, work: Path, n: int) -> tuple[list[dict], dict]:
    """``n`` training batches of ``method``'s row from the real data module, and its statistics."""
    cli = cpu_rows.build(cpu_rows.fit_args(method, data, work, n))
    dm = cli.datamodule
    dm.prepare_data()
    dm.setup("fit")
    out: list[dict] = []
    while len(out) < n:
        for b in dm.train_dataloader():
            out.append(b)
            if len(out) == n:
                break
    return out, dm.stats


class Trainer:
    """One copy's training step (what Lightning's automatic optimisation runs for PolicyModule)."""

    def __init__(self, s: Setup):
        self.s = s
        self.params = [p for p in s.model.networks().parameters()]
        self.opt = torch.optim.AdamW(self.params, **s.adamw)

    def step(self, batch: dict, seed: int) -> tuple[float, float]:
        m = self.s.model
        torch.manual_seed(seed)
        t0 = time.perf_counter()
        with self.s.forward_ctx():
            loss = m.losses(batch)["total"]
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params, 1.0)
        self.opt.step()
        if m.ema is not None:
            m.ema.update(m.networks())
        return time.perf_counter() - t0, float(loss.detach())


def compare(
    method, variant: str, data: Path, work: Path, batches: list[dict], stats: dict, warmup: int
) -> dict:
    base = Trainer(fresh(method, data, work / "a", stats))
    t_build = time.perf_counter()
    var = Trainer(VARIANTS[variant](fresh(method, data, work / "b", stats)))
    build_s = time.perf_counter() - t_build
    ta, tb, la, lb = [], [], [], []
    for i, batch in enumerate(batches):
        # Alternate which copy goes first, so neither always follows the other's cache misses.
        order = (base, var) if i % 2 == 0 else (var, base)
        res = {id(t): t.step(batch, seed=i) for t in order}
        (da, a), (db, b) = res[id(base)], res[id(var)]
        if i >= warmup:
            ta.append(da)
            tb.append(db)
        la.append(a)
        lb.append(b)
    batch = int(batches[0]["images"].shape[0])
    default_sps, variant_sps = batch * len(ta) / sum(ta), batch * len(tb) / sum(tb)
    extra = optimizer_alone(base, var) if variant.startswith("adamw") else {}
    return {
        **extra,
        "method": method.key,
        "variant": variant,
        "default_samples_per_s": round(default_sps, 2),
        "variant_samples_per_s": round(variant_sps, 2),
        "speedup": round(statistics.median(a / b for a, b in zip(ta, tb, strict=True)), 3),
        "max_rel_loss_diff": round(
            max(abs(x - y) / max(abs(x), 1e-8) for x, y in zip(la, lb, strict=True)), 5
        ),
        "steps_timed": len(ta),
        "warmup_steps": warmup,
        "build_s": round(build_s, 1),
    }


def optimizer_alone(base: Trainer, var: Trainer, reps: int = 20) -> dict:
    """The AdamW step alone, default against variant in turn on the last step's gradients: a small
    part of a step, so measured apart from the noise of the whole step."""
    ta, tb = [], []
    for i in range(reps):
        for t, out in ((base, ta), (var, tb)) if i % 2 == 0 else ((var, tb), (base, ta)):
            t0 = time.perf_counter()
            t.opt.step()
            out.append(time.perf_counter() - t0)
    return {
        "optimizer_ms_default": round(1000 * statistics.median(ta), 2),
        "optimizer_ms_variant": round(1000 * statistics.median(tb), 2),
        "optimizer_speedup": round(statistics.median(ta) / statistics.median(tb), 2),
    }


def attention_kernels(method, data: Path, work: Path, batch: dict, stats: dict) -> dict:
    """Attention kernel calls in one training step of ``method`` (profiled)."""
    from torch.profiler import ProfilerActivity, profile

    t = Trainer(fresh(method, data, work / "sdpa", stats))
    t.step(batch, 0)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        t.step(batch, 1)
    names: dict[str, int] = {}
    for e in prof.events():
        if "scaled_dot_product" in e.name or e.name in ("aten::softmax", "aten::_softmax"):
            names[e.name] = names.get(e.name, 0) + 1
    return names


def sdpa_row(method, data: Path, work: Path, batch: dict, stats: dict) -> dict:
    from timm.layers import use_fused_attn

    names = attention_kernels(method, data, work, batch, stats)
    calls = names.get("aten::scaled_dot_product_attention", 0)
    math = names.get("aten::_scaled_dot_product_attention_math", 0)
    if not calls:
        status = "no scaled_dot_product_attention call found"
    elif math:
        # CPU SDPA takes its fused kernel only without dropout: attention dropout falls back to math.
        status = (
            f"every attention is scaled_dot_product_attention; {math} of {calls} calls a step fall back "
            "to the unfused math kernel (attention dropout > 0 in training)"
        )
    else:
        status = "every attention is scaled_dot_product_attention on the fused CPU kernel"
    return {
        "method": method.key,
        "variant": "sdpa",
        "status": status,
        "timm_fused_attn": bool(use_fused_attn()),
        "kernels_per_step": names,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--methods", default="dp,mae_select")
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument(
        "--sdpa-methods",
        default="act,mae_select",
        help="methods whose attention kernels are counted (one profiled step each; profile.json has all)",
    )
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--steps", type=int, default=8, help="steps per copy, warm-up included")
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--data", default=None, help="demonstrations to reuse (default: collect 4 fresh ones)")
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "fast_paths.json"))
    p.add_argument("--merge", action="store_true", help="keep --out's rows of other (method, variant) pairs")
    args = p.parse_args(argv)
    methods = args.methods.split(",")
    variants = args.variants.split(",")
    sdpa_methods = [m for m in args.sdpa_methods.split(",") if m]
    checks = ((methods, cpu_rows.BY_KEY, "--methods"), (sdpa_methods, cpu_rows.BY_KEY, "--sdpa-methods"))
    for given, valid, name in (*checks, (variants, VARIANTS, "--variants")):
        bad = [x for x in given if x not in valid]
        if bad:
            p.error(f"{name} {bad}: choose from {', '.join(valid)}")
    cpu_rows.threads(args.threads)
    load_before = os.getloadavg()
    rows: list[dict] = []
    t0 = time.perf_counter()
    path = Path(args.out)
    command = "python bench/fast_paths.py " + " ".join(sys.argv[1:] if argv is None else argv)
    earlier: list[dict] = []
    if args.merge and path.exists():
        # Rows of earlier runs for other (method, variant) pairs; each row names the run it came from.
        mine = {(m, v) for m in methods for v in variants} | {(m, "sdpa") for m in sdpa_methods}
        before = json.loads(path.read_text())
        earlier = [r for r in before["rows"] if (r["method"], r["variant"]) not in mine]
        for r in earlier:  # rows written before rows named their run
            r.setdefault("command", before["command"])

    def keep(row: dict) -> None:
        row.update(command=command, loadavg_1min=round(os.getloadavg()[0], 2))
        rows.append(row)
        print(json.dumps(row), flush=True)
        save()

    def save() -> None:  # after every row: a long run cut short keeps what it measured
        out = {
            "command": command,
            "device": f"cpu, {torch.get_num_threads()} threads",
            "platform": platform.platform(),
            "torch": torch.__version__,
            "cpu_bf16": cpu_flags(),
            "loadavg_before": [round(x, 2) for x in load_before],
            "loadavg_now": [round(x, 2) for x in os.getloadavg()],
            "wall_s": round(time.perf_counter() - t0, 1),
            "rows": earlier + rows,
        }
        cpu_rows.write_json(path, out)

    with tempfile.TemporaryDirectory() as tmp:
        data = Path(args.data) if args.data else cpu_rows.collect_demos(Path(tmp) / "data")
        for key in dict.fromkeys([*sdpa_methods, *methods]):
            method = cpu_rows.BY_KEY[key]
            work = Path(tmp) / key
            batches, stats = batches_of(method, data, work / "data", args.steps)
            if key in sdpa_methods:
                keep(sdpa_row(method, data, work, batches[0], stats))
            for v in variants if key in methods else ():
                keep(compare(method, v, data, work, batches, stats, args.warmup))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
