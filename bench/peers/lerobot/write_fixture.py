"""Write a LeRobot v3.0 dataset with LeRobot's own writer, from maeselect's HDF5 demonstrations.

Runs in the peer venv (bench/peers/lerobot/.venv, `make peers`), never in maeselect's:

    python cli.py collect --task box_in_bin --episodes 3 --out /tmp/bib32 --image-size 32 --cameras top,left
    bench/peers/lerobot/.venv/bin/python -m bench lerobot_fixture \\
        --hdf5 /tmp/bib32 --out tests/data/fixtures/lerobot_box_in_bin

It calls ``LeRobotDataset.create``, ``add_frame`` per step, ``save_episode`` per episode and
``finalize`` (without which the parquet files stay incomplete), with LeRobot's default video codec
(libsvtav1, AV1). The result is what a LeRobot user has on disk after recording; maeselect's default
test suite reads the copy committed under tests/.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hdf5", required=True, help="folder of ACT-layout episode_*.hdf5 (maeselect collect)")
    p.add_argument("--out", required=True, help="dataset root to create (must not exist)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--frames", type=int, default=None, help="keep only the first N steps of each episode")
    p.add_argument("--fps", type=int, default=50)
    p.add_argument("--vcodec", default="libsvtav1", help="LeRobot's vcodec (libsvtav1 is its default)")
    args = p.parse_args(argv)

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    files = sorted(Path(args.hdf5).glob("*.hdf5"))[: args.episodes]
    if not files:
        print(f"no *.hdf5 in {args.hdf5}", file=sys.stderr)
        return 1
    with h5py.File(files[0], "r") as f:
        cameras = sorted(f["observations/images"].keys())
        state_dim = f["observations/qpos"].shape[1]
        action_dim = f["action"].shape[1]
        h, w = f[f"observations/images/{cameras[0]}"].shape[1:3]
        task = str(f.attrs.get("task", "demo"))
    features = {
        "observation.state": {
            "dtype": "float32",
            "shape": (state_dim,),
            "names": [f"q{i}" for i in range(state_dim)],
        },
        "action": {"dtype": "float32", "shape": (action_dim,), "names": [f"a{i}" for i in range(action_dim)]},
    }
    for cam in cameras:
        features[f"observation.images.{cam}"] = {
            "dtype": "video",
            "shape": (h, w, 3),
            "names": ["height", "width", "channels"],
        }
    out = Path(args.out)
    if out.exists():
        print(f"{out} exists; remove it first", file=sys.stderr)
        return 1
    # LeRobot refuses an existing root; write next to the target and rename when finalized.
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent if out.parent.exists() else None))
    root = tmp / "dataset"
    ds = LeRobotDataset.create(
        repo_id=f"maeselect/{out.name}",
        fps=args.fps,
        features=features,
        root=root,
        robot_type="maeselect_sim",
        use_videos=True,
        vcodec=args.vcodec,
    )
    for path in files:
        with h5py.File(path, "r") as f:
            qpos = f["observations/qpos"][()].astype(np.float32)
            action = f["action"][()].astype(np.float32)
            images = {c: f[f"observations/images/{c}"][()] for c in cameras}
        n = len(qpos) if args.frames is None else min(args.frames, len(qpos))
        for t in range(n):
            frame = {"observation.state": qpos[t], "action": action[t], "task": task}
            frame.update({f"observation.images.{c}": images[c][t] for c in cameras})
            ds.add_frame(frame)
        ds.save_episode()
        print(f"saved {path.name}: {n} frames")
    ds.finalize()
    out.parent.mkdir(parents=True, exist_ok=True)
    root.rename(out)
    shutil.rmtree(tmp, ignore_errors=True)
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    print(f"wrote {out}: {len(files)} episodes, cameras {cameras}, {size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
