"""`make demo`: the whole MAE-Select pipeline at a tiny size on the CPU, in about 10 minutes.

1. collect a small dataset with the scripted expert,
2. pretrain the MV-MAE briefly,
3. train MAE-Select (diffusion decoder) briefly; stage two switches on at half the epochs,
4. evaluate 10 episodes in closed loop with active view selection,
5. evaluate the same way the committed policy of demo_policy/: DP-Select on box_in_cabinet, a
   Diffusion Policy per camera with MAE-Select's viewpoint selector on top, trained once for about
   25 minutes on two cores (a policy trained for minutes rarely solves an episode; demo_policy/README.md
   says why this one is not MAE-Select),
6. say what came out and where, ending on the video (the chosen camera framed) and the picture of
   the cameras chosen to open.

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
COMMITTED = ROOT / "demo_policy" / "dp_select_box_in_cabinet.ckpt"
"""DP-Select on box_in_cabinet, trained once (demo_policy/README.md says how); the demo evaluates it
beside the MAE-Select it trains, to end on a policy that solves some episodes and chooses its camera."""
COMMITTED_WHAT = (
    "a Diffusion Policy per camera, 16 epochs each, and a selector trained on closed-loop episodes"
)
COMMITTED_EVAL = "eval_committed"
TASK = os.environ.get("DEMO_TASK", "box_in_bin")
EPISODES = os.environ.get("DEMO_EPISODES", "10")
EVAL_EPISODES = os.environ.get("DEMO_EVAL_EPISODES", "10")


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


def result_line(who: str, report: dict) -> str:
    stages = ", ".join(f"{k} {100 * v:.0f}%" for k, v in report["stage_fractions"].items())
    views = ", ".join(f"{cam} {n}" for cam, n in report["view_counts"]["overall"].items())
    return (
        f"{who}: {report['successes']}/{report['n_episodes']} episodes solved ({format_rate(report)} "
        f"with its 95% interval); stages reached: {stages}; cameras chosen, chunk by chunk: {views}."
    )


def ending(report: dict, policy_ckpt: Path, committed: dict | None = None) -> list[str]:
    """The demo's last lines: each policy's result in a sentence, what the demo made, and last the
    video and the picture to open (of the committed policy when it ran: it solves episodes)."""
    rel = lambda p: p.relative_to(ROOT)  # noqa: E731
    recon = sorted(
        OUT.glob("runs/maeselect/*/images/reconstruction_epoch*.png"), key=lambda p: p.stat().st_mtime
    )
    lines = ["", result_line(f"MAE-Select trained here on {report['task']}", report)]
    if committed is not None:
        lines.append(result_line(f"The committed DP-Select ({rel(COMMITTED)}: {COMMITTED_WHAT})", committed))
    lines += [
        "A policy trained for minutes on a CPU rarely finishes the task; the paper's sizes are in "
        "the configs (docs/training-and-configs.md).",
        "",
        "what the demo made:",
    ]
    if recon:
        lines.append(f"  MV-MAE reconstructions:     {rel(recon[-1])}")
    lines.append(f"  policy checkpoint:          {rel(policy_ckpt)}")
    runs = [(OUT / "eval", report)] + ([(OUT / COMMITTED_EVAL, committed)] if committed is not None else [])
    for folder, _ in runs:
        lines.append(f"  report, videos, views.png:  {rel(folder / 'eval.json')}, {rel(folder / 'videos')}/")
    # The episode to open: the best of either evaluation (a solved one when there is one).
    folder, shown = max(runs, key=lambda r: (shown_episode(r[1])["success"], r[0] != OUT / "eval"))
    ep = shown_episode(shown)
    lines += [
        "",
        "open these:",
        f"  video, the chosen camera framed in orange:  {rel(folder / ep['video'])}"
        + (" (solved)" if ep["success"] else ""),
        f"  the camera chosen at every step:            {rel(folder / 'views.png')}",
    ]
    return lines


def main() -> int:
    t0 = time.time()
    OUT.mkdir(exist_ok=True)
    configs = ROOT / "configs"
    # 72 px frames: the CPU overlays crop them to 64 for the networks.
    run(
        "1/5 collect",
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
        "2/5 pretrain the MV-MAE",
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
        "3/5 train MAE-Select",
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
        "4/5 evaluate",
        ["eval", "--ckpt_path", str(policy_ckpt), "--episodes", EVAL_EPISODES, "--out", "eval", "--video"],
    )
    report = json.loads((OUT / "eval" / "eval.json").read_text())
    committed = None
    if COMMITTED.is_file():
        run(
            "5/5 evaluate the committed policy (demo_policy/README.md)",
            ["eval", "--ckpt_path", str(COMMITTED), "--episodes", EVAL_EPISODES, "--out", COMMITTED_EVAL,
             "--video"],
        )  # fmt: skip
        committed = json.loads((OUT / COMMITTED_EVAL / "eval.json").read_text())
    else:
        print(f"\n(no {COMMITTED.relative_to(ROOT)} here, so no step 5; git checkout restores it)")
    print(f"\nthe demo took {(time.time() - t0) / 60:.1f} min")
    for line in ending(report, policy_ckpt, committed):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
