"""`make demo`: the whole MAE-Select pipeline at a tiny size on the CPU, in about 10-15 minutes.

1. collect a small dataset with the scripted expert,
2. pretrain the MV-MAE briefly,
3. train MAE-Select (diffusion decoder) briefly; stage two switches on at half the epochs,
4. evaluate 10 episodes in closed loop with active view selection,
5. print the eval.json summary and where the pictures are.

Every step is the command a user runs at paper scale, plus the CPU overlay and a few flags named
below; the README ("From the demo to the paper") says what each becomes at paper scale. All files
go under demo_out/ (the commands run there, so the configs' relative paths land there too).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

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
    print("\n=== summary (demo_out/eval/eval.json)")
    for key in (
        "task",
        "method",
        "n_episodes",
        "successes",
        "success_rate",
        "ci95",
        "stage_fractions",
        "view_counts",
    ):
        value = report.get(key)
        if key == "view_counts" and isinstance(value, dict):
            value = value.get("overall")
        print(f"{key:>16}: {value}")
    print("\npictures:")
    for p in sorted((OUT / "eval").rglob("*")) + sorted((OUT / "runs").rglob("*.png"))[-3:]:
        if p.suffix in (".png", ".mp4"):
            print("  ", p.relative_to(ROOT))
    print(f"\nthe demo took {(time.time() - t0) / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
