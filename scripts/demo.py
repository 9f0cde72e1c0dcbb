"""`make demo`: the whole MAE-Select pipeline at a tiny size on the CPU.

1. collect a small dataset with the scripted expert,
2. pretrain the MV-MAE briefly,
3. train MAE-Select (diffusion decoder) briefly, stage two switched on at half the epochs,
4. evaluate 10 episodes in closed loop with active view selection,
5. print the eval.json summary and where the pictures are.

Every step is the same command a user runs at paper scale, with the CPU overlay added; the README
("From the demo to the paper") says what each overlay value becomes at paper scale.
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


def run(step: str, args: list[str]) -> None:
    print(f"\n=== {step}: python cli.py {' '.join(args)}", flush=True)
    t0 = time.time()
    subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], check=True, cwd=ROOT)
    print(f"=== {step} done in {time.time() - t0:.0f} s", flush=True)


def last_checkpoint(run_dir: Path) -> Path:
    ckpts = sorted(run_dir.rglob("last.ckpt"), key=lambda p: p.stat().st_mtime)
    if not ckpts:
        raise SystemExit(f"no checkpoint was written under {run_dir}")
    return ckpts[-1]


def main() -> int:
    t0 = time.time()
    OUT.mkdir(exist_ok=True)
    data = OUT / "data"
    run(
        "1/4 collect",
        [
            "collect",
            "--task",
            TASK,
            "--episodes",
            "8",
            "--out",
            str(data),
            "--image-size",
            "64",
            "--workers",
            "2",
        ],
    )
    common = [f"--data.data_dir={data}", f"--trainer.default_root_dir={OUT}"]
    run(
        "2/4 pretrain MV-MAE",
        [
            "fit",
            "--config",
            f"configs/mae/{TASK}.yaml",
            "--config",
            "configs/mae/cpu.yaml",
            *common,
            f"--trainer.logger.init_args.save_dir={OUT / 'runs_mae'}",
        ],
    )
    mae_ckpt = last_checkpoint(OUT / "runs_mae")
    run(
        "3/4 train MAE-Select",
        [
            "fit",
            "--config",
            f"configs/{TASK}_mae_select.yaml",
            "--config",
            "configs/cpu.yaml",
            *common,
            f"--trainer.logger.init_args.save_dir={OUT / 'runs_policy'}",
            f"--model.init_args.mae_ckpt={mae_ckpt}",
        ],
    )
    policy_ckpt = last_checkpoint(OUT / "runs_policy")
    run(
        "4/4 evaluate",
        ["eval", "--ckpt_path", str(policy_ckpt), "--episodes", "10", "--out", str(OUT / "eval"), "--video"],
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
        print(f"{key:>16}: {report.get(key)}")
    print("\npictures:")
    for p in sorted((OUT / "eval").rglob("*")):
        if p.suffix in (".png", ".mp4"):
            print("  ", p.relative_to(ROOT))
    print(f"\nthe demo took {(time.time() - t0) / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
