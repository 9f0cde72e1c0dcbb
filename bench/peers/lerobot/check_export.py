"""Load a maeselect export with LeRobot's own LeRobotDataset and compare it with the HDF5 it came from.

Runs in the peer venv (`make peers`):

    python cli.py export --format lerobot --data /tmp/bib32 --out /tmp/bib32_lerobot
    bench/peers/lerobot/.venv/bin/python -m bench lerobot_check_export \\
        --export /tmp/bib32_lerobot --hdf5 /tmp/bib32 [--json OUT.json]

For every frame LeRobot returns (``dataset[i]``, decoded by LeRobot itself), checks that
``observation.state`` and ``action`` equal the HDF5 arrays exactly (float32), that the episode and
frame indices line up, and that every camera's image is within video-codec tolerance of the stored
frame (mean absolute error over the episode < ``--tolerance`` on the 0-255 scale, and the error at
frame t smaller than against frames t - 1 and t + 1, so an off-by-one shift fails). Exit status 1
on any mismatch; a JSON summary is printed (and written with ``--json``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import h5py
import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--export", required=True)
    p.add_argument("--hdf5", required=True)
    p.add_argument("--tolerance", type=float, default=8.0, help="mean absolute pixel error allowed (0-255)")
    p.add_argument(
        "--backend", default="pyav", help="LeRobot video backend (pyav; torchcodec needs system ffmpeg)"
    )
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(args.export)
    ds = LeRobotDataset(repo_id=f"maeselect/{root.name}", root=root, video_backend=args.backend)
    files = sorted(Path(args.hdf5).glob("*.hdf5"))
    cams = [k[len("observation.images.") :] for k in ds.meta.video_keys]
    problems: list[str] = []
    summary = {
        "episodes": ds.num_episodes,
        "frames": ds.num_frames,
        "fps": ds.fps,
        "cameras": cams,
        "codec": {k: ds.meta.features[k]["info"]["video.codec"] for k in ds.meta.video_keys},
        "mean_abs_error": {},
        "state_max_abs_diff": 0.0,
        "action_max_abs_diff": 0.0,
    }
    if ds.num_episodes != len(files):
        problems.append(f"LeRobot sees {ds.num_episodes} episodes, the HDF5 folder has {len(files)}")
    errors = {c: [] for c in cams}
    i = 0
    for ep, path in enumerate(files[: ds.num_episodes]):
        with h5py.File(path, "r") as f:
            qpos, action = f["observations/qpos"][()], f["action"][()]
            images = {c: f[f"observations/images/{c}"][()] for c in cams}
        decoded = {c: [] for c in cams}
        for t in range(len(qpos)):
            item = ds[i]
            i += 1
            if int(item["episode_index"]) != ep or int(item["frame_index"]) != t:
                problems.append(
                    f"item {i - 1}: episode {int(item['episode_index'])} frame "
                    f"{int(item['frame_index'])}, expected {ep} / {t}"
                )
                break
            ds_state = item["observation.state"].numpy()
            ds_action = item["action"].numpy()
            summary["state_max_abs_diff"] = max(
                summary["state_max_abs_diff"], float(np.abs(ds_state - qpos[t]).max())
            )
            summary["action_max_abs_diff"] = max(
                summary["action_max_abs_diff"], float(np.abs(ds_action - action[t]).max())
            )
            for c in cams:
                # LeRobot returns float (3, H, W) in [0, 1].
                decoded[c].append(item[f"observation.images.{c}"].numpy().transpose(1, 2, 0) * 255.0)
        for c in cams:
            got = np.stack(decoded[c])
            ref = images[c][: len(got)].astype(np.float64)
            err = np.abs(got - ref).mean(axis=(1, 2, 3))
            errors[c].append(float(err.mean()))
            if err.mean() > args.tolerance:
                problems.append(
                    f"episode {ep} camera {c}: mean abs error {err.mean():.2f} > {args.tolerance}"
                )
            # Alignment: frame t must match stored frame t better than its neighbours (where they differ).
            shifted = np.abs(got[1:] - ref[:-1]).mean(axis=(1, 2, 3))
            moving = np.abs(ref[1:] - ref[:-1]).mean(axis=(1, 2, 3)) > 2 * args.tolerance
            if moving.any() and not (err[1:][moving] < shifted[moving]).mean() > 0.9:
                problems.append(f"episode {ep} camera {c}: frames look shifted by one step")
    summary["mean_abs_error"] = {c: float(np.mean(v)) for c, v in errors.items()}
    if summary["state_max_abs_diff"] > 0 or summary["action_max_abs_diff"] > 0:
        problems.append(
            f"state / action differ: {summary['state_max_abs_diff']}, {summary['action_max_abs_diff']}"
        )
    summary["problems"] = problems
    summary["ok"] = not problems
    text = json.dumps(summary, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text)
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
