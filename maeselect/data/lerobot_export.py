"""``python cli.py export --format lerobot``: write demonstrations as a LeRobot v3.0 dataset.

    python cli.py export --format lerobot --data data/box_in_bin --out exports/box_in_bin
    python cli.py export --format lerobot --data data/box_in_bin --out OUT --codec h264 --cameras top

The episodes are read through the same reader interface training uses (any format the data module
reads), then written as LeRobot 0.4 writes a dataset: ``meta/info.json``, ``meta/stats.json``,
``meta/tasks.parquet``, ``meta/episodes/chunk-000/file-000.parquet``, ``data/chunk-000/file-000.parquet``
and one mp4 per camera (all episodes in one file, AV1 by default as in LeRobot). The dataset is
built in a temporary folder beside ``--out`` and renamed into place when complete, so ``--out``
either holds a whole dataset or nothing. ``bench/peers/lerobot/check_export.py`` loads the result
with LeRobot's own ``LeRobotDataset``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from maeselect.data.lerobot import ACTION, CAMERA_PREFIX, CODEBASE_VERSION, STATE
from maeselect.data.reader import DatasetError, EpisodeError, open_reader, scan_episodes
from maeselect.data.video import CODECS, VideoWriter

DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)


def _stats(x: np.ndarray, axis) -> dict:
    """LeRobot's per-feature statistics (min, max, mean, std, count, q01 .. q99) along ``axis``."""
    out = {
        "min": x.min(axis=axis),
        "max": x.max(axis=axis),
        "mean": x.mean(axis=axis),
        "std": x.std(axis=axis),
    }
    for q in QUANTILES:
        out[f"q{round(q * 100):02d}"] = np.quantile(x, q, axis=axis)
    out = {k: np.asarray(v, dtype=np.float64).tolist() for k, v in out.items()}
    out["count"] = [int(x.shape[0])]
    return out


def _image_stats(frames: list[np.ndarray]) -> dict:
    """Per-channel statistics of (N, H, W, 3) uint8 frames scaled to [0, 1], shaped (3, 1, 1) as LeRobot's."""
    x = (
        np.concatenate([f[:: max(1, len(f) // 100)] for f in frames]).reshape(-1, 3).astype(np.float64)
        / 255.0
    )
    stats = _stats(x, axis=0)
    shaped = {k: [[[c]] for c in v] for k, v in stats.items() if k != "count"}
    shaped["count"] = [int(sum(len(f) for f in frames))]
    return shaped


def _list_column(values: np.ndarray):
    import pyarrow as pa

    n, d = values.shape
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1).astype(np.float32)), d)


def _hf_features(state_dim: int, action_dim: int) -> dict:
    def vec(d):
        return {"feature": {"dtype": "float32", "_type": "Value"}, "length": d, "_type": "List"}

    scalar = {"dtype": "int64", "_type": "Value"}
    return {
        "info": {
            "features": {
                STATE: vec(state_dim),
                ACTION: vec(action_dim),
                "timestamp": {"dtype": "float32", "_type": "Value"},
                "frame_index": scalar,
                "episode_index": scalar,
                "index": scalar,
                "task_index": scalar,
            }
        }
    }


def _write_table(columns: dict, path: Path, metadata: dict | None = None) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(columns)
    if metadata:
        table = table.replace_schema_metadata({k: json.dumps(v) for k, v in metadata.items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def export_lerobot(
    data_dir: str | Path,
    out: str | Path,
    codec: str = "av1",
    cameras: list[str] | None = None,
    fps: int | None = None,
    data_format: str = "auto",
    progress: bool = True,
) -> Path:
    """Write the episodes of ``data_dir`` as a LeRobot v3.0 dataset at ``out`` (atomically).

    Args:
        codec: ``av1`` (LeRobot's default), ``h264`` or ``mpeg4``.
        cameras: the cameras to export (default: every camera of the data).
        fps: frame rate (default: the data's ``meta.json`` fps, else 50).

    Raises:
        FileExistsError: ``out`` exists. DatasetError / EpisodeError: bad input, naming the file.
    """
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"--out {out} exists; choose a new folder (the export never overwrites)")
    if codec not in CODECS:
        raise ValueError(f"--codec {codec!r} is not one of {list(CODECS)}")
    reader = open_reader(data_dir, data_format)
    cameras = list(cameras) if cameras else reader.cameras()
    if not cameras:
        raise DatasetError(f"{data_dir} offers no camera to export")
    infos = scan_episodes(reader, cameras, min_length=1, progress=progress)
    meta = reader.meta()
    fps = int(fps or meta.get("fps") or 50)
    task = str(meta.get("task") or infos[0].attrs.get("task") or "demonstration")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        _write(tmp, reader, infos, cameras, fps, task, codec, progress)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        reader.close()
    return out


def _write(root: Path, reader, infos, cameras, fps, task, codec, progress) -> None:
    import pyarrow as pa
    from tqdm import tqdm

    shapes = {c: infos[0].image_shapes[c] for c in cameras}
    for info in infos:
        for c in cameras:
            if info.image_shapes[c] != shapes[c]:
                raise EpisodeError(
                    info.path,
                    f"camera {c!r} frames are {info.image_shapes[c]}, but "
                    f"{infos[0].name} has {shapes[c]}; a LeRobot video needs one size",
                )
    writers = {}
    for c in cameras:
        path = root / VIDEO_PATH.format(video_key=CAMERA_PREFIX + c, chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        h, w = shapes[c]
        writers[c] = VideoWriter(path, fps, w, h, codec)
    samples = {c: [] for c in cameras}
    episodes, index = [], 0
    try:
        for ep, info in enumerate(
            tqdm(infos, desc=f"exporting {len(infos)} episodes", unit="episode", disable=not progress)
        ):
            start_s = index / fps
            for c in cameras:
                frames = reader.frames(info, c, 0, info.length)
                writers[c].write(frames)
                samples[c].append(frames[:: max(1, info.length // 20)])
            row = {
                "episode_index": ep,
                "tasks": [task],
                "length": info.length,
                "data/chunk_index": 0,
                "data/file_index": 0,
                "dataset_from_index": index,
                "dataset_to_index": index + info.length,
            }
            for c in cameras:
                key = CAMERA_PREFIX + c
                row.update(
                    {
                        f"videos/{key}/chunk_index": 0,
                        f"videos/{key}/file_index": 0,
                        f"videos/{key}/from_timestamp": start_s,
                        f"videos/{key}/to_timestamp": start_s + info.length / fps,
                    }
                )
            row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
            episodes.append(row)
            index += info.length
    finally:
        for w in writers.values():
            w.close()
    state = np.concatenate([i.qpos for i in infos]).astype(np.float32)
    action = np.concatenate([i.action for i in infos]).astype(np.float32)
    frame_index = np.concatenate([np.arange(i.length) for i in infos]).astype(np.int64)
    episode_index = np.concatenate([np.full(i.length, e) for e, i in enumerate(infos)]).astype(np.int64)
    timestamp = (frame_index / fps).astype(np.float32)
    _write_table(
        {
            STATE: _list_column(state),
            ACTION: _list_column(action),
            "timestamp": timestamp,
            "frame_index": frame_index,
            "episode_index": episode_index,
            "index": np.arange(index, dtype=np.int64),
            "task_index": np.zeros(index, np.int64),
        },
        root / DATA_PATH.format(chunk_index=0, file_index=0),
        {"huggingface": _hf_features(state.shape[1], action.shape[1])},
    )
    _write_table(
        {k: [r[k] for r in episodes] for k in episodes[0]},
        root / "meta" / "episodes" / "chunk-000" / "file-000.parquet",
    )
    # pandas' index metadata: LeRobot reads tasks.parquet with pandas and looks tasks up by the index.
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": "__index_level_0__",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
    }
    _write_table(
        {"task_index": np.zeros(1, np.int64), "__index_level_0__": [task]},
        root / "meta" / "tasks.parquet",
        {"pandas": pandas_meta},
    )
    stats = {STATE: _stats(state.astype(np.float64), 0), ACTION: _stats(action.astype(np.float64), 0)}
    for key, values in (
        ("timestamp", timestamp),
        ("frame_index", frame_index),
        ("episode_index", episode_index),
        ("index", np.arange(index)),
        ("task_index", np.zeros(index)),
    ):
        stats[key] = _stats(np.asarray(values, np.float64)[:, None], 0)
    for c in cameras:
        stats[CAMERA_PREFIX + c] = _image_stats(samples[c])
    (root / "meta" / "stats.json").write_text(json.dumps(stats, indent=1))
    features = {
        STATE: {
            "dtype": "float32",
            "shape": [state.shape[1]],
            "names": [f"q{i}" for i in range(state.shape[1])],
        },
        ACTION: {
            "dtype": "float32",
            "shape": [action.shape[1]],
            "names": [f"a{i}" for i in range(action.shape[1])],
        },
    }
    for c in cameras:
        h, w = shapes[c]
        features[CAMERA_PREFIX + c] = {
            "dtype": "video",
            "shape": [h, w, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": h,
                "video.width": w,
                "video.codec": codec,
                "video.pix_fmt": "yuv420p",
                "video.is_depth_map": False,
                "video.fps": fps,
                "video.channels": 3,
                "has_audio": False,
            },
        }
    for key, dtype in (
        ("timestamp", "float32"),
        ("frame_index", "int64"),
        ("episode_index", "int64"),
        ("index", "int64"),
        ("task_index", "int64"),
    ):
        features[key] = {"dtype": dtype, "shape": [1], "names": None}
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": "maeselect_sim",
        "total_episodes": len(infos),
        "total_frames": index,
        "total_tasks": 1,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{len(infos)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": features,
    }
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python cli.py export",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__,
    )
    p.add_argument("--format", required=True, choices=["lerobot"], help="the format to write (lerobot: v3.0)")
    p.add_argument("--data", required=True, help="the demonstrations to export (a folder of episode_*.hdf5)")
    p.add_argument("--out", required=True, help="the dataset folder to create (must not exist)")
    p.add_argument("--codec", default="av1", choices=list(CODECS), help="video codec (av1, as LeRobot)")
    p.add_argument("--cameras", default=None, help="comma-separated cameras (default: all)")
    p.add_argument(
        "--fps", type=int, default=None, help="frame rate (default: the data's meta.json, else 50)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cameras = [c for c in args.cameras.split(",") if c] if args.cameras else None
    try:
        out = export_lerobot(
            args.data,
            args.out,
            codec=args.codec,
            cameras=cameras,
            fps=args.fps,
            progress=not args.no_progress,
        )
    except (FileExistsError, DatasetError, EpisodeError, ValueError) as e:
        print(f"export: error: {e}", file=sys.stderr)
        return 1
    print(f"wrote LeRobot v3.0 dataset {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
