"""Training speed and peak memory of the MV-MAE at the paper's size and at our CPU size.

    python -m bench mae_speed                       # CPU, both sizes, writes bench/results/mae_speed.json
    python -m bench mae_speed --device cuda --amp bf16 --batch-paper 64

For each size, in a fresh subprocess (so peak memory is that size's alone), times full training steps
of :class:`maeselect.models.mvmae.MVMAE` on random inputs with two views: forward (Eq. 1 with the
configured masking) + backward, and AdamW's step separately, after warm-up iterations. Also times
``context()`` (one visible view, no grad), the cost the policy pays per chunk. Reports per-sample
figures and samples/s.

Memory: on CUDA ``torch.cuda.max_memory_allocated`` over the timed steps; on CPU the process's peak
resident set (``resource.getrusage``) and its growth over the resident set before the first step
(the activations and optimiser state; the baseline holds Python, torch and the weights).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import resource
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from bench.paths import RESULTS

OUT = RESULTS / "mae_speed.json"

# The two sizes of configs/mae/<task>.yaml and configs/mae/cpu.yaml (two views, the box tasks' 7-D state).
SIZES = {
    "paper": dict(
        num_views=2, image_size=224, patch_size=16, embed_dim=512, depth=12, num_heads=8,
        decoder_embed_dim=512, decoder_depth=8, decoder_num_heads=8, state_dim=7, mask_ratio=0.9,
        masked_views=1, target="pixels", loss_on="all",
    ),
    "cpu": dict(
        num_views=2, image_size=64, patch_size=8, embed_dim=64, depth=2, num_heads=4,
        decoder_embed_dim=64, decoder_depth=1, decoder_num_heads=4, state_dim=7, mask_ratio=0.75,
        masked_views=1, target="pixels", loss_on="all",
    ),
}  # fmt: skip


def rss_mb() -> float:
    """Current resident set of this process in MiB (Linux /proc)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux reports KiB


def measure(
    size: str, device: str, batch: int, iters: int, warmup: int, threads: int, amp: str, queue
) -> None:
    """Run in a subprocess; put the result dict (or an error string) on ``queue``."""
    try:
        import torch
        from tqdm import tqdm

        from maeselect.models.mvmae import MVMAE

        torch.set_num_threads(threads)
        torch.manual_seed(0)
        dev = torch.device(device)
        cfg = SIZES[size]
        model = MVMAE(**cfg).to(dev)
        opt = torch.optim.AdamW(model.parameters(), lr=1.5e-4, betas=(0.9, 0.95), weight_decay=0.05)
        s = cfg["image_size"]
        images = torch.rand(batch, cfg["num_views"], 3, s, s, device=dev)
        qpos = torch.randn(batch, cfg["state_dim"], device=dev)
        dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(amp)

        def sync() -> None:
            if dev.type == "cuda":
                torch.cuda.synchronize()

        def step() -> tuple[float, float]:
            t0 = time.perf_counter()
            with torch.autocast(dev.type, dtype=dtype, enabled=dtype is not None):
                loss = model(images, qpos).loss
            loss.backward()
            sync()
            t1 = time.perf_counter()
            opt.step()
            opt.zero_grad(set_to_none=True)
            sync()
            return t1 - t0, time.perf_counter() - t1

        baseline = rss_mb()
        for _ in tqdm(range(warmup), desc=f"{size} warm-up", leave=False):
            step()
        if dev.type == "cuda":
            torch.cuda.reset_peak_memory_stats(dev)
        fwd_bwd, opt_step = [], []
        for _ in tqdm(range(iters), desc=f"{size} b={batch}", leave=False):
            a, b = step()
            fwd_bwd.append(a)
            opt_step.append(b)
        peak_cuda = torch.cuda.max_memory_allocated(dev) / 2**20 if dev.type == "cuda" else None

        ids = torch.zeros(batch, 1, dtype=torch.long, device=dev)
        model.eval()
        with torch.no_grad(), torch.autocast(dev.type, dtype=dtype, enabled=dtype is not None):
            model.context(images[:, :1], ids, qpos)
            sync()
            t0 = time.perf_counter()
            for _ in range(iters):
                model.context(images[:, :1], ids, qpos)
            sync()
            ctx = (time.perf_counter() - t0) / iters

        fb = sum(fwd_bwd) / len(fwd_bwd)
        op = sum(opt_step) / len(opt_step)
        queue.put(
            dict(
                size=size,
                config=cfg,
                batch=batch,
                iters=iters,
                warmup=warmup,
                params_m=round(sum(p.numel() for p in model.parameters()) / 1e6, 3),
                visible_tokens=(cfg["num_views"] - model.masked_views) * model.keep_per_view,
                fwd_bwd_s_per_iter=round(fb, 4),
                fwd_bwd_samples_per_s=round(batch / fb, 3),
                fwd_bwd_ms_per_sample=round(1000 * fb / batch, 2),
                adamw_step_s=round(op, 4),
                train_step_samples_per_s=round(batch / (fb + op), 3),
                context_samples_per_s=round(batch / ctx, 2),
                peak_cuda_mb=None if peak_cuda is None else round(peak_cuda, 1),
                rss_before_mb=round(baseline, 1),
                peak_rss_mb=round(peak_rss_mb(), 1),
                peak_rss_growth_mb=round(peak_rss_mb() - baseline, 1),
            )
        )
    except Exception as e:  # reported by the parent, which keeps the other sizes' results
        queue.put(f"{type(e).__name__}: {e}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="auto", help="cpu, cuda, cuda:N or auto (cuda when available)")
    p.add_argument("--sizes", default="cpu,paper", help=f"comma list of {sorted(SIZES)}")
    p.add_argument("--batch-paper", type=int, default=None, help="batch at the paper size (CPU 4, GPU 64)")
    p.add_argument(
        "--batch-cpu", type=int, default=16, help="batch at the CPU size (configs/mae/cpu.yaml: 16)"
    )
    p.add_argument("--iters", type=int, default=None, help="timed iterations (GPU 20; CPU 3 paper, 20 cpu)")
    p.add_argument("--warmup", type=int, default=None, help="untimed iterations first (CPU 1, GPU 5)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    p.add_argument("--amp", choices=["none", "bf16", "fp16"], default="none", help="autocast dtype")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args(argv)

    import torch

    device = ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device
    if device.startswith("cuda") and not torch.cuda.is_available():
        p.error("--device cuda but torch sees no CUDA device")
    gpu = device.startswith("cuda")
    sizes = [s for s in args.sizes.split(",") if s]
    bad = [s for s in sizes if s not in SIZES]
    if bad:
        p.error(f"unknown size(s) {bad}; valid: {sorted(SIZES)}")
    iters = {size: args.iters or (20 if gpu or size == "cpu" else 3) for size in SIZES}
    warmup = args.warmup if args.warmup is not None else (5 if gpu else 1)
    batches = {"paper": args.batch_paper or (64 if gpu else 4), "cpu": args.batch_cpu}

    ctx = mp.get_context("spawn")
    results, errors = [], {}
    for size in sizes:
        queue = ctx.Queue()
        proc = ctx.Process(
            target=measure,
            args=(size, device, batches[size], iters[size], warmup, args.threads, args.amp, queue),
        )
        proc.start()
        out = queue.get()
        proc.join()
        if isinstance(out, str):
            errors[size] = out
            print(f"{size}: FAILED {out}", file=sys.stderr)
            continue
        results.append(out)
        if gpu:
            mem = f"peak CUDA {out['peak_cuda_mb']} MiB"
        else:
            mem = f"peak RSS {out['peak_rss_mb']} MiB (+{out['peak_rss_growth_mb']} over the start)"
        print(
            f"{size:6s} b={out['batch']:3d}: fwd+bwd {out['fwd_bwd_samples_per_s']:8.2f} samples/s "
            f"({out['fwd_bwd_ms_per_sample']:.1f} ms/sample), "
            f"train step {out['train_step_samples_per_s']:.2f}/s, "
            f"context() {out['context_samples_per_s']:.1f}/s, {mem}, {out['params_m']} M params"
        )
    device_name = torch.cuda.get_device_name(device) if gpu else (platform.processor() or platform.machine())
    from bench.jsonio import atomic_json

    atomic_json(
        args.out,
        dict(
            command="python -m bench mae_speed " + " ".join(argv if argv is not None else sys.argv[1:]),
            date=datetime.now(UTC).isoformat(timespec="seconds"),
            device=device,
            device_name=device_name,
            cpu_count=os.cpu_count(),
            threads=args.threads,
            amp=args.amp,
            torch=torch.__version__,
            results=results,
            errors=errors,
        ),
        indent=2,
    )
    print(f"wrote {args.out}")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
