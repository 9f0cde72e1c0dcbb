"""`make demo`: the whole MAE-Select pipeline at a tiny size on the CPU, in about 10 minutes.

1. collect a small dataset with the scripted expert,
2. pretrain the MV-MAE briefly,
3. train MAE-Select (diffusion decoder) briefly; stage two switches on at half the epochs,
4. evaluate 10 episodes in closed loop with active view selection,
5. say what came out and where: the video with the chosen camera framed, views.png, the MV-MAE's
   reconstructions, the report and the checkpoint.

Every step is the command a user runs at paper scale, plus the CPU overlay and a few flags named
below; docs/training-and-configs.md ("From the demo to the paper") says what each becomes at paper
scale. All files go under demo_out/ (the commands run there, so the configs' relative paths land
there too).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a clone, installed or not

from maeselect.eval.report import format_rate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "demo_out"
TASK = os.environ.get("DEMO_TASK", "box_in_bin")
EPISODES = os.environ.get("DEMO_EPISODES", "10")


def run(step: str, args: list[str]) -> None:
    print(f"\n=== {step}: python cli.py {' '.join(args)}", flush=True)
    t0 = time.time()
    subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], check=True, cwd=OUT)
    print(f"=== {step} done in {time.time() - t0:.0f} s", flush=True)


def newest(pattern: str) -> Path:
    found = sorted(OUT.glob(pattern), key=lambda p: p.stat().st_mtime)
    if not found:
        raise SystemExit(f"nothing matches demo_out/{pattern}")
    return found[-1]


def shown_episode(report: dict) -> dict:
    """The episode whose video to point at: a success when there is one (else the one that got
    furthest), so the first video a newcomer opens shows the most."""
    return max(report["episodes"], key=lambda e: (bool(e["success"]), e["max_reward"], -e["seed"]))


def ending(report: dict, policy_ckpt: Path) -> list[str]:
    """The demo's last lines: the result in one sentence, then what it made and where."""
    rel = lambda p: p.relative_to(ROOT)  # noqa: E731
    ep = shown_episode(report)
    views = ", ".join(f"{cam} {n}" for cam, n in report["view_counts"]["overall"].items())
    stages = ", ".join(f"{k} {100 * v:.0f}%" for k, v in report["stage_fractions"].items())
    recon = sorted(
        OUT.glob("runs/maeselect/*/images/reconstruction_epoch*.png"), key=lambda p: p.stat().st_mtime
    )
    lines = [
        "",
        f"MAE-Select on {report['task']}: {report['successes']}/{report['n_episodes']} episodes solved "
        f"({format_rate(report)} with its 95% interval); stages reached: {stages}.",
        f"The selector chose, chunk by chunk: {views}.",
        "A policy trained for minutes on a CPU rarely finishes the task; the paper's sizes are in "
        "the configs (docs/training-and-configs.md).",
        "",
        "what the demo made:",
        f"  video, chosen camera framed in orange:  {rel(OUT / 'eval' / ep['video'])}"
        + (" (solved)" if ep["success"] else ""),
        f"    (one per episode in {rel(OUT / 'eval' / 'videos')}/)",
        f"  chosen camera over time, all episodes:  {rel(OUT / 'eval' / 'views.png')}",
    ]
    if recon:
        lines.append(f"  MV-MAE reconstructions:                 {rel(recon[-1])}")
    lines += [
        f"  evaluation report:                      {rel(OUT / 'eval' / 'eval.json')}",
        f"  policy checkpoint:                      {rel(policy_ckpt)}",
    ]
    return lines


def main() -> int:
    t0 = time.time()
    OUT.mkdir(exist_ok=True)
    configs = ROOT / "configs"
    # 72 px frames: the CPU overlays crop them to 64 for the networks.
    run(
        "1/4 collect",
        [
            "collect",
            "--task",
            TASK,
            "--episodes",
            EPISODES,
            "--out",
            f"data/{TASK}",
            "--image-size",
            "72",
            "--workers",
            "2",
        ],
    )
    run(
        "2/4 pretrain the MV-MAE",
        [
            "fit",
            "--config",
            str(configs / "mae" / f"{TASK}.yaml"),
            "--config",
            str(configs / "mae" / "cpu.yaml"),
            f"--data.init_args.episodes={EPISODES}",  # all it collected (the overlay's default is 6)
            "--trainer.max_epochs=12",
        ],
    )
    mae_ckpt = OUT / "runs" / "mae" / TASK / "last.ckpt"
    run(
        "3/4 train MAE-Select",
        [
            "fit",
            "--config",
            str(configs / f"{TASK}_mae_select.yaml"),
            "--config",
            str(configs / "cpu.yaml"),
            f"--model.init_args.mae_ckpt={mae_ckpt}",
            f"--data.init_args.episodes={EPISODES}",
            "--trainer.max_epochs=12",
            "--trainer.limit_train_batches=20",
        ],
    )
    policy_ckpt = newest("runs/maeselect/*/checkpoints/last.ckpt")
    run(
        "4/4 evaluate",
        ["eval", "--ckpt_path", str(policy_ckpt), "--episodes", "10", "--out", "eval", "--video"],
    )
    report = json.loads((OUT / "eval" / "eval.json").read_text())
    print(f"\nthe demo took {(time.time() - t0) / 60:.1f} min")
    for line in ending(report, policy_ckpt):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
