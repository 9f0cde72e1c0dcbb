"""Does a trained policy look at its images? An open-loop check on stored demonstrations.

With few demonstrations a policy can learn to read where the arm is heading from qpos and ignore
its cameras (it then fails in closed loop as soon as it leaves the demonstrated states). For each
of the first ``--episodes`` demonstrations and each step ``t`` of ``--steps``, this feeds the
checkpoint's policy the episode's qpos at ``t`` twice: once with the episode's own frames, once with
another episode's frames at the same step (episode ``i + 1``, cyclically), under the same sampling
noise. It reports the mean absolute error (physical units, all action dimensions) of the predicted
chunk against the demonstrated one in both cases, and that of the best layout-blind guess, the
demonstrations' mean chunk at ``t``:

- ``other_frames / own_frames`` near 1: the frames do not change the chunk (the policy does not
  look); well above 1: it does.
- ``own_frames`` above ``mean_chunk``: at that step the policy knows less than the average chunk.

    .venv/bin/python -m bench image_reliance \\
        --ckpt repro/box_in_cabinet/runs/dp_top/version_0/checkpoints/last.ckpt \\
        --data repro/box_in_cabinet/data --out bench/results/image_reliance_box_in_cabinet_dp_top.json

Fixed-view policies are shown the views they were trained on; MAE-Select needs ``--views``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import h5py
import numpy as np


def load_episodes(data: Path, n: int, views: list[str], steps: list[int], size: int) -> list[dict]:
    """The first ``n`` episodes of ``data`` (the data module's order and checks): qpos (L, S),
    action (L, A), and per view the frames at ``steps`` fitted to the policy's ``size`` as the data
    module fits them (t -> (size, size, 3) uint8), so episodes of any frame size can be checked."""
    from maeselect.data.episodes import IMAGES, EpisodeError, list_episodes, read_episode
    from maeselect.data.transforms import fit_frames

    files = list_episodes(data)[:n]
    if len(files) < 2:
        raise SystemExit(
            f"image_reliance: {data} holds {len(files)} episode(s); swapping frames needs 2 or more"
        )
    out = []
    for path in files:
        try:
            info = read_episode(path, views, min_length=1)
        except EpisodeError as e:
            raise SystemExit(f"image_reliance: {e}") from e
        there = sorted({t for t in steps if t < info.length})  # h5py reads increasing indices
        with h5py.File(path, "r") as f:
            frames = {v: fit_frames(f[f"{IMAGES}/{v}"][there], size).transpose(0, 2, 3, 1) for v in views}
        out.append(
            {
                "qpos": info.qpos,
                "action": info.action,
                "frames": {v: dict(zip(there, frames[v], strict=True)) for v in views},
            }
        )
    return out


def measure(policy, episodes: list[dict], views: list[str], steps: list[int]) -> list[dict]:
    """Per step: mean |chunk - demonstrated chunk| with own frames, other frames and the mean chunk."""
    from maeselect.contract import Observation

    t_chunk = int(policy.chunk_size)
    rows = []
    for t in steps:
        usable = [e for e in episodes if t + t_chunk <= len(e["action"])]
        if len(usable) < 2:
            raise SystemExit(f"image_reliance: step {t} + chunk {t_chunk} is past the end of the episodes")
        target = np.stack([e["action"][t : t + t_chunk] for e in usable])  # (N, T, A)
        own, other = [], []
        for i, e in enumerate(usable):
            swap = usable[(i + 1) % len(usable)]
            for frames, errs in ((e["frames"], own), (swap["frames"], other)):
                policy.reset(0)  # the same sampling noise for both
                obs = Observation({v: frames[v][t] for v in views}, e["qpos"][t], t)
                errs.append(float(np.abs(policy.act(obs).actions - target[i]).mean()))
        mean_chunk = float(np.abs(target - target.mean(0)).mean())
        own_e, other_e = float(np.mean(own)), float(np.mean(other))
        rows.append(
            {
                "t": t,
                "own_frames": round(own_e, 5),
                "other_frames": round(other_e, 5),
                "ratio": round(other_e / own_e, 3) if own_e > 0 else None,
                "mean_chunk": round(mean_chunk, 5),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", required=True, help="a policy checkpoint")
    ap.add_argument("--data", required=True, help="a folder of demonstrations (ACT-layout HDF5)")
    ap.add_argument("--views", help="cameras to feed, 'a' or 'a,b' (default: the policy's fixed views)")
    ap.add_argument("--episodes", type=int, default=8, help="demonstrations used (8)")
    ap.add_argument("--steps", default="0,20,40,100", help="steps t checked (0,20,40,100)")
    ap.add_argument("--out", help="JSON written (default: print only)")
    args = ap.parse_args(argv)

    import torch

    from bench.jsonio import atomic_json
    from maeselect.policy import CheckpointPolicy

    torch.set_num_threads(1)
    policy = CheckpointPolicy.from_checkpoint(args.ckpt)
    views = args.views.split(",") if args.views else policy.views
    if not views:
        raise SystemExit(
            "image_reliance: this policy chooses its view (MAE-Select); give --views, e.g. --views top"
        )
    unknown = [v for v in views if v not in policy.cameras]
    if unknown:
        raise SystemExit(
            f"image_reliance: --views {unknown} are not among the policy's cameras {policy.cameras}"
        )
    steps = [int(s) for s in args.steps.split(",")]
    episodes = load_episodes(Path(args.data), args.episodes, views, steps, int(policy.image_size))
    rows = measure(policy, episodes, views, steps)
    report = {
        "checkpoint": str(args.ckpt),
        "data": str(args.data),
        "views": views,
        "episodes": args.episodes,
        "chunk_size": policy.chunk_size,
        "steps": rows,
    }
    for r in rows:
        print(
            f"t {r['t']:4d}: own frames {r['own_frames']:.4f}, other frames {r['other_frames']:.4f} "
            f"(x{r['ratio']}), mean chunk {r['mean_chunk']:.4f}"
        )
    if args.out:
        atomic_json(args.out, report, indent=2)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
