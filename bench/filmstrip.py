"""Where in an episode two policies part: one evaluation seed of each, as frames side by side.

Each checkpoint runs one closed-loop episode from the same seed (the same initial state) with its
video on; the frames at ``--steps`` become one row of a picture, every checkpoint a row, so a
reader sees at which step one policy carries on and the other does not.

    R=repro/box_in_bin_disturbance/epochs16/runs C=version_0/checkpoints/last.ckpt
    .venv/bin/python -m bench filmstrip --seed 100002 --views left --steps 100,140,180,220,299 \\
        --ckpt "MAE-Diffusion left=$R/mae_diffusion_left/$C" \\
        --ckpt "best MAE-Select variant=$R/mae_select_cf_all_per_view/$C" \\
        --out bench/results/filmstrip_box_in_bin_disturbance_epochs16.png

Writes the picture and a JSON beside it (each row's checkpoint, outcome and stages).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import textwrap
from pathlib import Path

from bench.jsonio import atomic_json
from maeselect.checkpoints import run_name
from maeselect.eval.plots import save_figure


def labelled(spec: str) -> tuple[str, str]:
    """``"label=path"`` (or a bare path, labelled by its run folder) -> (label, path)."""
    label, sep, path = spec.partition("=")
    if not sep:
        path, label = spec, run_name(spec)
    if not Path(path).exists():
        raise SystemExit(f"--ckpt {spec!r}: no checkpoint at {path}")
    return label, path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", action="append", required=True, help="'label=checkpoint', once per row")
    ap.add_argument("--seed", type=int, default=100_000, help="the evaluation seed (100000)")
    ap.add_argument("--views", help="'select', a camera or 'a,b' on every chunk (default: the policy's)")
    ap.add_argument("--steps", default="0,60,120,180,240,299", help="the steps shown")
    ap.add_argument("--out", required=True, help="the PNG written (a JSON goes beside it)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1: beside training fits more threads only slow it down)")
    a = ap.parse_args(argv)
    import imageio.v3 as iio
    import matplotlib.pyplot as plt
    import torch

    torch.set_num_threads(a.threads)
    from maeselect.eval.rollout import evaluate
    from maeselect.policy import CheckpointPolicy

    rows = [(label, path, CheckpointPolicy.from_checkpoint(path)) for label, path in map(labelled, a.ckpt)]
    tasks = {label: policy.task for label, _, policy in rows}
    if len(set(tasks.values())) > 1:
        # One seed means one scene only within a task; rows of two tasks would not compare.
        raise SystemExit(f"--ckpt: the checkpoints are of different tasks ({tasks}); give one task's")
    task = rows[0][2].task
    steps = [int(s) for s in a.steps.split(",")]
    shown, record = [], {"seed": a.seed, "views": a.views, "steps": steps, "rows": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (label, path, policy) in enumerate(rows):
            out = Path(tmp) / str(i)
            rep = evaluate(
                policy, None, [a.seed], out, video=True, views=a.views, progress=False,
                video_cameras="all", resume=False, plot=False,
            )
            frames = iio.imread(out / "videos" / f"seed_{a.seed}.mp4")
            late = [s for s in steps if s >= len(frames)]
            if late:
                raise SystemExit(f"--steps {late}: the episode of {label!r} has {len(frames)} frames")
            shown.append((label, rep, [frames[s] for s in steps]))
            record["rows"].append({
                "label": label, "checkpoint": path, "success": rep["successes"] == 1,
                "stage_fractions": rep["stage_fractions"],
            })
    fig, axes = plt.subplots(len(shown), len(steps), figsize=(3.2 * len(steps), 1.7 * len(shown) + 0.5),
                             squeeze=False)
    for r, (label, rep, frames) in enumerate(shown):
        outcome = "placed" if rep["successes"] else "not placed"
        for c, frame in enumerate(frames):
            ax = axes[r][c]
            ax.imshow(frame)
            ax.set_xticks([]), ax.set_yticks([])
            if r == 0:
                ax.set_title(f"step {steps[c]}", fontsize=9)
            if c == 0:
                ax.set_ylabel(textwrap.fill(f"{label} ({outcome})", 22), fontsize=8)
    fig.suptitle(f"{task}, seed {a.seed}, looking from {a.views or 'its own views'}", fontsize=10)
    fig.tight_layout()
    save_figure(fig, a.out)
    record["task"] = task
    record["command"] = "python -m bench filmstrip " + " ".join(argv if argv is not None else sys.argv[1:])
    atomic_json(Path(a.out).with_suffix(".json"), record, indent=2)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
