"""Where the time goes: the performance table, written to bench/results/perf.json.

Measured in one run, side by side, on this machine:

1. training samples/s of each entry of ``ENTRIES`` and inference latency per chunk (median, p95)
   against the chunk's duration (T / 50 Hz: the time the robot takes to execute it), via
   ``bench/policy_speed.measure_side_by_side``: the entries take turns, one step each per round,
   so a change in the machine's load falls on all of them alike. Two CPU sizes: ``cpu``
   (``configs/cpu.yaml`` on the experiment configs: chunk 100, decoder dropout 0.1) and ``tables``
   (the same with the CPU tables' chunk and decoder settings from ``bench/repro_cpu.yaml``:
   chunk 20, no dropout, clean-chunk prediction, the ResNet baselines' token trunk); ``--paper``
   adds the paper size;
2. the targets of ``TARGETS`` at each CPU size, each a ratio of two entries of the same run
   (MAE-Select's cost per sample over MAE-Diffusion's, with the paper's gradients: at most 2.2);
3. loader throughput divided by what MAE-Select consumes in training (target >= 4): the real
   ``ChunkDataModule`` (RAM cache, 0 workers, batch 32, chunk pairs) over freshly collected 72 px
   ``box_in_bin`` episodes, against MAE-Select's CPU-size training samples/s;
4. for a CPU-size MAE-Select checkpoint at chunk 20: evaluation wall time per episode (physics,
   rendering, policy) and the policy's latency per chunk split into its fixed part and its DDIM steps,
   against the chunk's duration;
5. the saving from rendering only the selected camera instead of all candidate cameras;
6. collection episodes/min against the raw physics-and-render rate (from
   ``bench/results/sim_speed.json``, written by ``bench/sim_speed.py``);
7. the third target, a Table 1 row's minutes to a validation plateau (at most 60), from the
   training run that ``bench/plateau.py`` judged (``--plateau``): a plateau is a property of a
   whole training run, so it is copied, with its command, not measured here.

``--copy-only`` refreshes 6 and 7 in an existing ``--out`` file without measuring anything.

An entry is a config and CLI overrides: a fast path is measured by adding, e.g.,
``Entry("mae_select_frozen", "mae_select", ("--model.init_args.freeze_mae=true",))`` to ``ENTRIES``
and a ``Target`` that divides two entries.

    .venv/bin/python -m bench perf            # about 3 minutes on 2 cores
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch
import yaml

from bench.fit import NO_LOGGER, fit_args
from bench.jsonio import atomic_json
from bench.paths import RESULTS, ROOT
from bench.plateau import epoch_label
from bench.policy_speed import measure_side_by_side

TASK = "box_in_bin"
CHUNK = 20


@dataclass(frozen=True)
class Entry:
    """One measured row: ``configs/box_in_bin_<config>.yaml`` (+ ``configs/cpu.yaml`` at the CPU size)
    with ``args``, CLI overrides applied last."""

    key: str
    config: str
    args: tuple[str, ...] = ()


FROZEN = ("--model.init_args.freeze_mae=true",)
CACHED = (*FROZEN, "--model.init_args.context_cache=true")
CONTEXT_STE = ("--model.init_args.objective_args={space: context}",)
ENTRIES = (
    Entry("dp", "dp"),
    Entry("mae_diffusion", "mae_diffusion"),  # its config's default: both cameras, one chunk
    # One fixed camera: what MAE-Select sees of each chunk, so the 2.2x target compares the cost of
    # selecting (two chunks, the selector), not of a second camera.
    Entry("mae_diffusion_top", "mae_diffusion", ("--model.init_args.views=[top]",)),
    Entry("mae_select", "mae_select"),
    # The frozen-MV-MAE fast path (issue 19): contexts under no_grad, no L_MAE, the estimator in
    # context space; then with every frame's context cached (the steady state after one epoch:
    # the timed batch repeats, so its contexts come from the cache).
    Entry("mae_select_frozen", "mae_select", (*FROZEN, *CONTEXT_STE)),
    Entry("mae_select_cached", "mae_select", (*CACHED, *CONTEXT_STE)),
    Entry("mae_select_cf_cached", "mae_select", (*CACHED, "--model.init_args.objective=counterfactual")),
)


@dataclass(frozen=True)
class Target:
    """``numerator``'s cost per sample over ``denominator``'s (both CPU-size entries): at most ``bound``.
    ``views`` says what each side looks at, so that a ratio is read as the comparison it is."""

    name: str
    numerator: str
    denominator: str
    bound: float
    what: str
    views: tuple[str, str]


TARGETS = (
    Target(
        "mae_select_cost_over_mae_diffusion",
        "mae_select",
        "mae_diffusion_top",
        2.2,
        "MAE-Select's training cost per sample over one-camera MAE-Diffusion's, the paper's gradients",
        (
            "MAE-Select: one camera a chunk (the selector's), on two chunks (t and t+T), and the selector",
            "MAE-Diffusion: one fixed camera (top), on one chunk",
        ),
    ),
    Target(
        "mae_select_cached_cost_over_paper",
        "mae_select_cached",
        "mae_select",
        0.25,
        "MAE-Select on the frozen, cached MV-MAE against the paper's path: at least 4x its samples/s",
        ("MAE-Select, frozen and cached MV-MAE", "MAE-Select, the paper's path"),
    ),
)


def chunk_seconds(chunk_size: int) -> float:
    """The time the robot takes to execute one chunk: T / the task's control rate (50 Hz)."""
    from maeselect.sim.registry import make

    return chunk_size / make(TASK).fps


def with_chunk_budget(row: dict) -> dict:
    """``row`` plus its chunk's duration and its median latency per chunk as a share of it."""
    duration_ms = 1000 * chunk_seconds(row["chunk_size"])
    return {
        **row,
        "chunk_duration_ms": round(duration_ms, 1),
        "latency_over_chunk_duration": round(row["latency_ms_median"] / duration_ms, 4),
    }


def tables_overrides(config: str) -> tuple[str, ...]:
    """CLI overrides that give an entry the CPU tables' size (``bench/repro_cpu.yaml``)."""
    size = yaml.safe_load((ROOT / "bench" / "repro_cpu.yaml").read_text())
    data = size["policy"]["data"]["init_args"]
    out = [f"--data.init_args.chunk_size={data['chunk_size']}"]
    out += [f"--model.init_args.decoder.init_args.{k}={v}" for k, v in size["diffusion"].items()]
    if config == "dp":  # the ResNet rows' trunk of the tables
        resnet = ", ".join(f"{k}: {v}" for k, v in size["resnet"]["diffusion"].items())
        out.append(f"--model.init_args.resnet={{{resnet}}}")
    return tuple(out)


def targets(rows: list[dict], size: str = "cpu") -> dict:
    sps = {r["method"]: r["train_samples_per_s"] for r in rows if r["size"] == size}
    out = {}
    for t in TARGETS:
        if t.numerator in sps and t.denominator in sps:
            ratio = sps[t.denominator] / sps[t.numerator]  # cost per sample = 1 / samples per s
            out[t.name] = {
                "what": t.what,
                "ratio": round(ratio, 2),
                "bound": t.bound,
                "met": ratio <= t.bound,
                "views": {"numerator": t.views[0], "denominator": t.views[1]},
            }
    return out


def loader_rate(data_dir: Path, batches: int = 30) -> float:
    from maeselect.data import ChunkDataModule

    dm = ChunkDataModule(
        str(data_dir),
        cameras=["top", "left"],
        chunk_size=CHUNK,
        image_size=72,
        crop_size=64,
        batch_size=32,
        num_workers=0,
        val_fraction=0.0,
        pairs=True,
        cache="ram",
    )
    dm.prepare_data()
    dm.setup("fit")
    it, n, t0 = iter(dm.train_dataloader()), 0, None
    for i in range(batches + 1):
        try:
            batch = next(it)
        except StopIteration:
            it = iter(dm.train_dataloader())
            batch = next(it)
        if i == 0:
            t0 = time.perf_counter()  # the first batch warms the cache and the loader up
        else:
            n += batch["images"].shape[0]
    return n / (time.perf_counter() - t0)


def train_checkpoint(data_dir: Path, out: Path) -> Path:
    """A real CPU-size MAE-Select checkpoint at chunk 20 (a few steps: timing does not need skill)."""
    from maeselect.train import build_cli

    args = [
        "fit",
        *fit_args(
            [f"configs/{TASK}_mae_select.yaml", "configs/cpu.yaml"],
            data_dir=data_dir,
            logger=NO_LOGGER,
            epochs=1,
            extra=[
                f"--data.init_args.chunk_size={CHUNK}",
                "--trainer.limit_train_batches=3",
                "--trainer.limit_val_batches=0",
                "--trainer.enable_progress_bar=false",
                f"--trainer.default_root_dir={out}",
            ],
        ),
    ]
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore")
        cli = build_cli(args)
    path = out / "perf.ckpt"
    cli.trainer.save_checkpoint(path)
    return path


def eval_split(ckpt: Path, out: Path, episodes: int, device: str = "cpu") -> dict:
    from maeselect.eval.rollout import evaluate
    from maeselect.policy import CheckpointPolicy

    policy = CheckpointPolicy.from_checkpoint(ckpt, device=device)
    report = evaluate(policy, TASK, range(100000, 100000 + episodes), out, progress=False, plot=False)
    t = report["timing"]
    total = sum(t.get(k, 0.0) for k in ("physics_s", "rendering_s", "policy_s"))
    per = {k: round(t.get(k, 0.0) / episodes, 3) for k in ("physics_s", "rendering_s", "policy_s")}
    per["total_s"] = round(total / episodes, 3)
    return {
        "episodes": episodes,
        "per_episode_s": per,
        "renders_per_step": report.get("renders_per_step"),
        "chunks_per_episode": report["episode_len"] / CHUNK,
    }


def latency_split(ckpt: Path, device: str = "cpu", reps: int = 30) -> dict:
    """Per-chunk policy latency split into its fixed part (context, selector) and per DDIM step, and
    against the chunk's duration (below 1: the next chunk is ready before the robot finishes this one).

    ``act`` is timed with the configured DDIM steps and with one; the difference over the step
    difference is the cost of one denoiser pass.
    """
    import numpy as np

    from maeselect.contract import Observation
    from maeselect.policy import CheckpointPolicy

    policy = CheckpointPolicy.from_checkpoint(ckpt, device=device)
    decoder = policy.module.decoder
    size = policy.image_size
    first = policy.reset(100000)
    rng = np.random.default_rng(0)
    obs = Observation(
        images={first[0]: rng.integers(0, 256, (size, size, 3), dtype=np.uint8)},
        qpos=np.zeros(policy.module.hparams.state_dim),
        step=0,
    )
    configured = decoder.num_inference_steps

    def median_ms(steps: int) -> float:
        decoder.num_inference_steps = steps
        policy.act(obs)
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            policy.act(obs)
            times.append(time.perf_counter() - t0)
        return 1000 * sorted(times)[len(times) // 2]

    full, one = median_ms(configured), median_ms(1)
    decoder.num_inference_steps = configured
    per_step = (full - one) / (configured - 1) if configured > 1 else 0.0
    duration_ms = 1000 * chunk_seconds(policy.module.hparams.chunk_size)
    return {
        "ddim_steps": configured,
        "chunk_duration_ms": round(duration_ms, 1),
        "latency_over_chunk_duration": round(full / duration_ms, 4),
        "ms_per_chunk": round(full, 2),
        "ms_per_chunk_1_step": round(one, 2),
        "ms_per_ddim_step": round(per_step, 2),
        "ms_fixed": round(one - per_step, 2),
    }


def render_saving(episode_len: int, size: int = 72, reps: int = 30) -> dict:
    from maeselect.sim.registry import make

    task = make(TASK)
    task.reset(0)
    cams = list(task.default_cameras)
    cost = {}
    for cam in cams:
        task.render(cam, size)
        t0 = time.perf_counter()
        for _ in range(reps):
            task.render(cam, size)
        cost[cam] = (time.perf_counter() - t0) / reps
    chunks = episode_len / CHUNK
    one = sum(cost.values()) / len(cost)
    return {
        "ms_per_render": {k: round(1000 * v, 2) for k, v in cost.items()},
        "selected_only_s_per_episode": round(chunks * one, 3),
        "all_candidates_s_per_episode": round(chunks * sum(cost.values()), 3),
        "saving_fraction": round(1 - one / sum(cost.values()), 3),
    }


PLATEAU = RESULTS / "epochs30" / "plateau_paper_path.json"


def copied(result: dict, plateau: Path) -> dict:
    """``result`` with the figures other benchmarks measured: collection (``sim_speed.json``) and
    the plateau target (``plateau``, written by ``bench/plateau.py``)."""
    sim = RESULTS / "sim_speed.json"
    if sim.exists():
        s = json.loads(sim.read_text())
        result["collection"] = {
            task: {
                w: {k: v[w][k] for k in ("collect_eps_per_min", "raw_eps_per_min", "ratio")}
                for w in ("workers_1", "workers_2")
            }
            for task, v in ((t, d["collection"]) for t, d in s["tasks"].items())
        }
        result["collection"]["source"] = "bench/results/sim_speed.json (python -m bench sim_speed)"
    if plateau.exists():
        p = json.loads(plateau.read_text())
        keep = ("task", "row", "metric", "epochs", "plateau_epoch", "minutes_to_plateau", "train_minutes")
        where = plateau.resolve()
        result["plateau"] = {
            "what": "a Table 1 row at the CPU size reaches a validation plateau (three epochs within "
            f"{p['within']:.0%}) within {p['target_minutes']:.0f} minutes",
            "target_minutes": p["target_minutes"],
            "rows": [
                {
                    **{k: r.get(k) for k in keep},
                    "plateau_at_epoch": epoch_label(r.get("plateau_epoch")),
                    "met": bool(r["meets_target"]),
                }
                for r in p["rows"]
            ],
            "source": f"{where.relative_to(ROOT) if where.is_relative_to(ROOT) else where} ({p['command']})",
        }
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--paper", action="store_true", help="also the paper size (slow on a CPU)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--device", default="cpu", help="torch device of training and of the policy (cpu, cuda)")
    p.add_argument("--batch-paper", type=int, default=4, help="batch at the paper size (a GPU: 32)")
    p.add_argument("--out", default=str(RESULTS / "perf.json"))
    p.add_argument("--plateau", default=str(PLATEAU), help="bench/plateau.py's JSON of the plateau target")
    p.add_argument("--copy-only", action="store_true", help="refresh only the copied figures of --out")
    args = p.parse_args(argv)
    if args.copy_only:
        path = Path(args.out)
        if not path.exists():
            raise SystemExit(f"perf: --copy-only needs an existing --out file; {path} does not exist")
        atomic_json(path, copied(json.loads(path.read_text()), Path(args.plateau)), indent=2)
        print(f"refreshed the copied figures of {path}")
        return 0
    torch.set_num_threads(os.cpu_count() or 1)
    device = torch.device(args.device)
    from maeselect.sim.collect import collect

    result: dict = {"command": "python -m bench perf " + " ".join(sys.argv[1:] if argv is None else argv)}
    cuda = device.type == "cuda"
    result["device"] = torch.cuda.get_device_name(device) if cuda else f"cpu x{os.cpu_count()}"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = tmp / "data"
        collect(TASK, data, episodes=4, image_size=72, seed=0, workers=1, progress=False)
        entries = [(e.config, e.args, e.key) for e in ENTRIES]
        rows = measure_side_by_side(entries, True, 32, 5, 20, device)
        tables = [(c, (*tables_overrides(c), *a), k) for c, a, k in entries]
        rows += [{**r, "size": "tables"} for r in measure_side_by_side(tables, True, 32, 5, 20, device)]
        if args.paper:
            reps = 20 if device.type == "cuda" else 3
            rows += measure_side_by_side(
                entries, False, args.batch_paper, 2 if reps == 3 else 10, reps, device
            )
        result["training_and_latency"] = [with_chunk_budget(r) for r in rows]
        result["targets"] = targets(rows)
        result["targets_tables_size"] = targets(rows, "tables")
        consume = next(
            r["train_samples_per_s"] for r in rows if r["method"] == "mae_select" and r["size"] == "cpu"
        )
        produce = loader_rate(data)
        result["loader"] = {
            "loader_samples_per_s": round(produce, 1),
            "mae_select_train_samples_per_s": consume,
            "ratio": round(produce / consume, 1),
            "target": 4,
        }
        ckpt = train_checkpoint(data, tmp)
        result["evaluation"] = eval_split(ckpt, tmp / "eval", args.episodes, args.device)
        result["latency_split"] = latency_split(ckpt, args.device)
        result["rendering"] = render_saving(int(result["evaluation"]["chunks_per_episode"] * CHUNK))
    copied(result, Path(args.plateau))
    path = Path(args.out)
    atomic_json(path, result, indent=2)
    print(json.dumps({k: v for k, v in result.items() if k != "training_and_latency"}, indent=2))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
