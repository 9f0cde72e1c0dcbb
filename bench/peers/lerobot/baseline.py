"""The LeRobot peer baseline (issue 20, item 4): LeRobot's own ACT and Diffusion Policy, trained by
``lerobot-train`` at the CPU size and budget of our rows, evaluated in our simulator on our seeds.

For each row (``act``, ``dp``): train with ``bench/peers/lerobot/train.sh`` (resumed when its
folder holds a checkpoint; skipped when the step asked for is saved), read the training speed from
lerobot-train's log, evaluate the checkpoint through ``evaluate.LeRobotPolicy`` and write the row to
``bench/results/lerobot_peer_<task>.json`` at once (atomically), beside our rows of the same task and
camera from ``bench/results/repro_<task>.json``.

Run with the peer venv, after exporting our demonstrations' training episodes (see
bench/BENCHMARKS_peers.md for the whole sequence):

    bench/peers/lerobot/.venv/bin/python -m bench lerobot_baseline --task phone_on_base \\
        --data repro/peers/phone_on_base/data --export repro/peers/phone_on_base/lerobot_front_train \\
        --work repro/peers/phone_on_base

``--step N`` evaluates the checkpoint saved at step N without training further (a run cut short).
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import shlex
import statistics
import subprocess
import time
from pathlib import Path

from bench.jsonio import atomic_json
from bench.paths import RESULTS, ROOT
from bench.peers.lerobot.evaluate import LeRobotPolicy, train_seeds_of

BATCH = 32
BUDGET_STEPS = 3380  # our phone_on_base rows: 10 epochs x 338 batches of 32 (45 training episodes)
ROWS = {"act": ("LeRobot ACT", "act_{view}"), "dp": ("LeRobot Diffusion Policy", "dp_{view}")}
# "step:1K smpl:32K ... updt_s:1.296 data_s:0.405": lerobot-train abbreviates counts (K, M)
LOG_LINE = re.compile(r"step:([0-9.]+)([KM]?) smpl:\S+ .*?updt_s:([0-9.]+) data_s:([0-9.]+)")
SCALE = {"": 1, "K": 1_000, "M": 1_000_000}


def training_speed(log: Path) -> dict:
    """Samples/s of lerobot-train from its log lines (each averages the steps since the last line).

    Returns ``samples_per_s`` (over all logged steps: batch / mean seconds a step), the median of
    the windows, the seconds a step split into the update and the data loading, and the last step.
    """
    text = log.read_text(errors="replace")
    windows = [(round(float(s) * SCALE[k]), float(u), float(d)) for s, k, u, d in LOG_LINE.findall(text)]
    if not windows:
        return {}
    per_step = [u + d for _, u, d in windows]
    return {
        "samples_per_s": round(BATCH / statistics.fmean(per_step), 2),
        "samples_per_s_median_window": round(BATCH / statistics.median(per_step), 2),
        "update_s": round(statistics.fmean(u for _, u, _ in windows), 3),
        "data_s": round(statistics.fmean(d for _, _, d in windows), 3),
        "logged_steps": windows[-1][0],
    }


def our_rows(task: str, view: str) -> dict:
    """Our rows of ``task`` on camera ``view`` from bench/results/repro_<task>.json (empty if none)."""
    path = RESULTS / f"repro_{task}.json"
    if not path.exists():
        return {}
    rows = json.loads(path.read_text())["rows"]
    keep = (
        "label",
        "successes",
        "n_episodes",
        "success_rate",
        "ci95",
        "stage_fractions",
        "steps",
        "train_wall_s",
        "val_action_l1",
        "command",
        "commit",
    )
    out = {}
    for key in (f"act_{view}", f"dp_{view}"):
        if key in rows:
            r = rows[key]
            out[key] = {k: r[k] for k in keep if k in r}
            if "train_wall_s" in r and "steps" in r:
                out[key]["samples_per_s"] = round(BATCH * r["steps"] / r["train_wall_s"], 2)
    return out


def versions() -> dict:
    from importlib.metadata import version

    import torch

    return {"lerobot": version("lerobot"), "torch": torch.__version__, "python": platform.python_version()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", required=True)
    p.add_argument("--view", default="front", help="the one camera of the export (default front)")
    p.add_argument("--data", required=True, help="our HDF5 demonstrations (their seeds)")
    p.add_argument("--export", required=True, help="the LeRobot export of their training episodes")
    p.add_argument("--work", required=True, help="folder for runs/<row> and eval/<row>_<step>")
    p.add_argument("--rows", default="act,dp", help="comma-separated: act, dp")
    p.add_argument("--steps", type=int, default=BUDGET_STEPS, help=f"budget (default {BUDGET_STEPS})")
    p.add_argument("--step", type=int, default=None, help="evaluate the checkpoint of this step; no training")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=100000)
    p.add_argument("--results", default=None, help="default bench/results/lerobot_peer_<task>.json")
    a = p.parse_args(argv)
    work = Path(a.work)
    results = Path(a.results) if a.results else RESULTS / f"lerobot_peer_{a.task}.json"
    doc = json.loads(results.read_text()) if results.exists() else {}
    doc.update(
        {
            "task": a.task,
            "view": a.view,
            "budget_steps": a.steps,
            "batch_size": BATCH,
            "host": f"{platform.node()} ({platform.machine()})",
            "versions": versions(),
            "ours": our_rows(a.task, a.view),
        }
    )
    doc.setdefault("rows", {})
    # A "speed" section already in the file (CPU seconds a step of both sides, measured once: see
    # docs/history/one-off-experiments.md) is kept as it is.
    for row in [r.strip() for r in a.rows.split(",") if r.strip()]:
        if row not in ROWS:
            raise SystemExit(f"--rows: unknown row {row!r}; choose from {sorted(ROWS)}")
        run = work / "runs" / row
        train_cmd = ["bash", "bench/peers/lerobot/train.sh", row, a.export, str(run), str(a.steps)]
        step = a.step if a.step is not None else a.steps
        ckpt = run / "checkpoints" / f"{step:06d}" / "pretrained_model"
        if a.step is None and not ckpt.is_dir():
            log = run.with_suffix(".log")
            log.parent.mkdir(parents=True, exist_ok=True)
            with log.open("a") as f:
                subprocess.run(train_cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, check=True)
        if not ckpt.is_dir():
            have = sorted(p.name for p in (run / "checkpoints").glob("[0-9]*")) if run.exists() else []
            raise SystemExit(f"{ckpt}: no checkpoint of step {step}; saved steps: {have or 'none'}")
        speed = training_speed(run.with_suffix(".log")) if run.with_suffix(".log").exists() else {}
        out = work / "eval" / f"{row}_{step}"
        eval_cmd = [
            "bench/peers/lerobot/.venv/bin/python",
            "-m",
            "bench",
            "lerobot_evaluate",
            "--checkpoint",
            str(ckpt),
            "--task",
            a.task,
            "--data",
            a.data,
            "--out",
            str(out),
            "--episodes",
            str(a.episodes),
            "--seed",
            str(a.seed),
        ]
        from maeselect.eval.rollout import evaluate

        t0 = time.perf_counter()
        policy = LeRobotPolicy(ckpt, task=a.task, train_seeds=train_seeds_of(a.data))
        rep = evaluate(policy, a.task, range(a.seed, a.seed + a.episodes), out, progress=False, plot=False)
        label, ours = ROWS[row]
        # another baseline.py (the other row, run beside this one) may have written since we read it
        if results.exists():
            doc["rows"] = {**doc["rows"], **json.loads(results.read_text()).get("rows", {})}
        doc["rows"][f"lerobot_{row}_{a.view}"] = {
            "label": label,
            "views": [a.view],
            "ours": ours.format(view=a.view),
            "successes": rep["successes"],
            "n_episodes": rep["n_episodes"],
            "success_rate": rep["success_rate"],
            "ci95": rep["ci95"],
            "stage_fractions": rep["stage_fractions"],
            "steps": step,
            "budget_steps": a.steps,
            "train": speed,
            "eval_wall_s": round(time.perf_counter() - t0, 1),
            "eval_seeds": [a.seed, a.seed + a.episodes - 1],
            "parameters": sum(p.numel() for p in policy.policy.parameters()),
            "commands": {"train": shlex.join(train_cmd), "evaluate": shlex.join(eval_cmd)},
            "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
        atomic_json(results, doc, indent=2)
        print(f"{label} ({step} steps): {rep['successes']}/{rep['n_episodes']} {rep['stage_fractions']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
