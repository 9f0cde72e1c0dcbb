"""The ``lerobot`` format: reading a LeRobot v3.0 dataset (:class:`LeRobotReader`).

Layout (as LeRobot 0.4 writes it; many episodes share one file):

- ``meta/info.json``: ``codebase_version`` ("v3.0"), ``fps``, ``features``, ``data_path`` and
  ``video_path`` templates, totals;
- ``meta/episodes/chunk-*/file-*.parquet``: one row per episode: ``episode_index``, ``length``,
  where its rows lie (``data/chunk_index``, ``data/file_index``, ``dataset_from_index``,
  ``dataset_to_index``) and, per camera, its video segment (``videos/<key>/chunk_index``,
  ``file_index``, ``from_timestamp``, ``to_timestamp``);
- ``data/chunk-*/file-*.parquet``: one row per step: ``observation.state``, ``action``,
  ``episode_index``, ``frame_index``, ..., and image features stored as encoded PNG;
- ``videos/observation.images.<camera>/chunk-*/file-*.mp4``: video features.

The state is ``observation.state``, the action ``action``, a camera ``<camera>`` is the feature
``observation.images.<camera>`` (dtype ``video`` or ``image``). Episodes keep LeRobot's order
(``episode_index``); each is named ``episode_<index:06d>``. Video is decoded with PyAV
(:mod:`maeselect.data.video`); the data module's RAM cache decodes every frame once.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from maeselect.data.reader import DatasetError, EpisodeError, EpisodeInfo, EpisodeReader
from maeselect.data.video import VideoError, VideoPool, probe

CODEBASE_VERSION = "v3.0"
STATE = "observation.state"
ACTION = "action"
CAMERA_PREFIX = "observation.images."
INFO = Path("meta") / "info.json"
EPISODES_DIR = Path("meta") / "episodes"
LAYOUT = (
    "a LeRobot v3.0 dataset: meta/info.json (codebase_version v3.0), meta/episodes/*/*.parquet, "
    "data/*/*.parquet with observation.state and action, cameras as observation.images.<camera>"
)


def _read_parquet(path: Path, columns: list[str] | None = None):
    import pyarrow.parquet as pq

    if not path.is_file():
        raise EpisodeError(path, "does not exist; the dataset is incomplete (was finalize() called?)")
    try:
        return pq.read_table(path, columns=columns)
    except Exception as e:  # ArrowInvalid for a truncated file ("magic bytes not found"), KeyError...
        raise EpisodeError(
            path,
            f"unreadable parquet ({type(e).__name__}: {e}); the file may be truncated "
            "or written without finalize()",
        ) from e


def _matrix(table, column: str, path: Path) -> np.ndarray:
    """A list / fixed-size-list column of ``table`` as (N, D) float64."""
    col = table.column(column).combine_chunks()
    n = len(col)
    if n == 0:
        return np.zeros((0, 0))
    try:
        flat = col.flatten().to_numpy(zero_copy_only=False)
    except AttributeError:  # a scalar column: one dimension
        flat = col.to_numpy(zero_copy_only=False)
    if flat.size % n:
        raise EpisodeError(path, f"column {column!r} has rows of different lengths; expected fixed-size rows")
    return np.asarray(flat, dtype=np.float64).reshape(n, flat.size // n)


class LeRobotReader(EpisodeReader):
    """Reads a LeRobot v3.0 dataset rooted at ``data_dir``."""

    format = "lerobot"
    layout = LAYOUT

    def __init__(self, data_dir: str | Path):
        super().__init__(data_dir)
        self._info: dict | None = None
        self._episodes: dict[int, dict] | None = None
        self._data: dict[Path, tuple] = {}
        self.videos = VideoPool()

    # -- metadata ----------------------------------------------------------------------------------
    def info(self) -> dict:
        """``meta/info.json``, checked for the codebase version and the features maeselect needs.

        Raises:
            DatasetError: missing or unreadable, another ``codebase_version``, or no state / action.
        """
        if self._info is not None:
            return self._info
        path = self.data_dir / INFO
        if not path.is_file():
            raise DatasetError(f"{path} does not exist; expected {LAYOUT}")
        try:
            info = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise DatasetError(f"{path}: unreadable JSON ({e}); expected LeRobot's info.json") from e
        version = info.get("codebase_version") if isinstance(info, dict) else None
        if version != CODEBASE_VERSION:
            hint = (
                " (LeRobot v2.x: convert it with LeRobot's convert_dataset_v21_to_v30 script)"
                if isinstance(version, str) and version.startswith("v2")
                else ""
            )
            raise DatasetError(
                f"{path}: codebase_version {version!r}; maeselect reads LeRobot datasets of version "
                f"{CODEBASE_VERSION!r} only{hint}"
            )
        features = info.get("features")
        if not isinstance(features, dict):
            raise DatasetError(f"{path}: no 'features' object; expected LeRobot's info.json")
        for key in (STATE, ACTION):
            if key not in features:
                raise DatasetError(
                    f"{path}: no feature {key!r} (features: {sorted(features)}); maeselect trains on "
                    f"{STATE} and {ACTION}"
                )
        if not info.get("fps"):
            raise DatasetError(f"{path}: no 'fps'; expected the frame rate of the recording")
        self._info = info
        return info

    def cameras(self) -> list[str]:
        feats = self.info()["features"]
        return sorted(
            k[len(CAMERA_PREFIX) :]
            for k, v in feats.items()
            if k.startswith(CAMERA_PREFIX) and v.get("dtype") in ("video", "image")
        )

    def meta(self) -> dict:
        info = self.info()
        return {"fps": info["fps"], "robot_type": info.get("robot_type"), "format": self.format}

    def _episode_table(self) -> dict[int, dict]:
        if self._episodes is not None:
            return self._episodes
        info = self.info()
        files = sorted((self.data_dir / EPISODES_DIR).glob("chunk-*/file-*.parquet"))
        if not files:
            raise DatasetError(
                f"{self.data_dir / EPISODES_DIR} holds no chunk-*/file-*.parquet; expected {LAYOUT}"
            )
        episodes: dict[int, dict] = {}
        for path in files:
            try:
                table = _read_parquet(path)
            except EpisodeError as e:
                raise DatasetError(str(e)) from e
            names = [n for n in table.column_names if not n.startswith("stats/")]
            for row in table.select(names).to_pylist():
                row["_meta_file"] = path
                episodes[int(row["episode_index"])] = row
        total = info.get("total_episodes")
        if total is not None and total != len(episodes):
            raise DatasetError(
                f"{self.data_dir / INFO} says total_episodes = {total} but {self.data_dir / EPISODES_DIR} "
                f"lists {len(episodes)} episodes; the dataset is incomplete or was not finalized"
            )
        self._episodes = dict(sorted(episodes.items()))
        return self._episodes

    def list_episodes(self) -> list[str]:
        if not (self.data_dir / INFO).is_file():
            return []
        return [f"episode_{i:06d}" for i in self._episode_table()]

    # -- one episode ------------------------------------------------------------------------------
    def _path(self, template_key: str, **fields) -> Path:
        template = self.info().get(template_key)
        if not template:
            raise DatasetError(f"{self.data_dir / INFO}: no {template_key!r}")
        return self.data_dir / template.format(**fields)

    def _data_file(self, path: Path) -> tuple:
        """(episode_index (N,), frame_index (N,), state (N, S), action (N, A), table) of one data file
        (the last one read is kept: the episodes of a file are read in a row)."""
        if path not in self._data:
            feats = self.info()["features"]
            image_keys = [
                k for k in feats if k.startswith(CAMERA_PREFIX) and feats[k].get("dtype") == "image"
            ]
            cols = ["episode_index", "frame_index", STATE, ACTION, *image_keys]
            table = _read_parquet(path)
            missing = [c for c in cols if c not in table.column_names]
            if missing:
                raise EpisodeError(path, f"lacks column(s) {missing}; it has {table.column_names}")
            table = table.select(cols)
            episode = table.column("episode_index").to_numpy()
            frame = table.column("frame_index").to_numpy()
            self._data = {
                path: (episode, frame, _matrix(table, STATE, path), _matrix(table, ACTION, path), table)
            }
        return self._data[path]

    def read_episode(self, name: str, cameras: list[str], min_length: int) -> EpisodeInfo:
        index = int(name.rsplit("_", 1)[-1])
        row = self._episode_table().get(index)
        meta_file = self.data_dir / EPISODES_DIR
        if row is None:
            raise EpisodeError(meta_file, f"has no episode {index}")
        meta_file = row["_meta_file"]
        feats = self.info()["features"]
        offered = self.cameras()
        missing = [c for c in cameras if c not in offered]
        if missing:
            raise EpisodeError(
                self.data_dir / INFO,
                f"has no camera(s) {missing} (no feature observation.images.<camera>); the dataset's "
                f"cameras are {offered}, the data module is configured with cameras {cameras}",
            )
        data_path = self._path(
            "data_path", chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
        )
        ep_col, frame_col, state, action, _ = self._data_file(data_path)
        rows = np.flatnonzero(ep_col == index)
        length = int(row["length"])
        if len(rows) != length:
            raise EpisodeError(
                data_path,
                f"episode_{index:06d} has {len(rows)} rows but {meta_file} gives length {length}; lengths "
                "disagree (truncated data or stale metadata)",
            )
        if length < min_length:
            raise EpisodeError(
                data_path,
                f"episode_{index:06d} has {length} steps; expected at least "
                f"{min_length} (two chunks of chunk_size steps)",
            )
        if not np.array_equal(frame_col[rows], np.arange(length)):
            raise EpisodeError(data_path, f"episode_{index:06d}: frame_index is not 0..{length - 1} in order")
        qpos, act = state[rows], action[rows]
        for key, values in ((STATE, qpos), (ACTION, act)):
            bad = ~np.isfinite(values).all(axis=1)
            if bad.any():
                raise EpisodeError(
                    data_path,
                    f"episode_{index:06d}: {key!r} holds NaN or inf at "
                    f"{int(bad.sum())} step(s) (first: {np.flatnonzero(bad)[:5].tolist()})",
                )
        source = {"index": index, "rows": rows, "data_path": data_path, "videos": {}}
        shapes = {}
        fps = float(self.info()["fps"])
        for cam in cameras:
            key = CAMERA_PREFIX + cam
            shape = feats[key].get("shape") or []
            if len(shape) != 3 or shape[-1] != 3:
                raise EpisodeError(
                    self.data_dir / INFO, f"feature {key!r} has shape {shape}; expected [H, W, 3]"
                )
            shapes[cam] = (int(shape[0]), int(shape[1]))
            if feats[key]["dtype"] == "video":
                source["videos"][cam] = self._check_video(row, key, length, fps, meta_file)
        return EpisodeInfo(
            path=data_path,
            qpos=qpos.astype(np.float32),
            action=act.astype(np.float32),
            image_shapes=shapes,
            attrs={"task": (row.get("tasks") or [None])[0]},
            name=f"episode_{index:06d}",
            source=source,
        )

    def _check_video(
        self, row: dict, key: str, length: int, fps: float, meta_file: Path
    ) -> tuple[Path, float]:
        """(mp4 path, from_timestamp) of the episode's segment, after checking the file covers it."""
        try:
            chunk, file = row[f"videos/{key}/chunk_index"], row[f"videos/{key}/file_index"]
            start, stop = float(row[f"videos/{key}/from_timestamp"]), float(row[f"videos/{key}/to_timestamp"])
        except KeyError as e:
            raise EpisodeError(
                meta_file, f"episode {row['episode_index']} has no video columns for {key!r}"
            ) from e
        path = self._path("video_path", video_key=key, chunk_index=chunk, file_index=file)
        if abs((stop - start) * fps - length) > 1:
            raise EpisodeError(
                meta_file,
                f"episode {row['episode_index']}: the {key} segment {start:.3f}-{stop:.3f} s holds "
                f"{(stop - start) * fps:.1f} frames at {fps:g} fps but the episode has {length}; "
                "lengths disagree",
            )
        try:
            facts = self._probe(path)
        except VideoError as e:
            raise EpisodeError(e.path, e.problem) from e
        if facts["duration_s"] is not None and facts["duration_s"] + 0.5 / fps < stop:
            raise EpisodeError(
                path,
                f"lasts {facts['duration_s']:.3f} s but episode {row['episode_index']} needs it up to "
                f"{stop:.3f} s ({meta_file}); the mp4 is truncated or the metadata disagrees",
            )
        return path, start

    def _probe(self, path: Path) -> dict:
        cache = self.__dict__.setdefault("_probed", {})
        if path not in cache:
            cache[path] = probe(path)
        return cache[path]

    # -- frames -----------------------------------------------------------------------------------
    def frames(self, info: EpisodeInfo, camera: str, start: int, stop: int) -> np.ndarray:
        video = info.source["videos"].get(camera)
        if video is not None:
            path, from_s = video
            try:
                return self.videos.segment(path, from_s, float(self.info()["fps"]), start, stop)
            except VideoError as e:
                raise EpisodeError(e.path, f"{info.name} camera {camera!r}: {e.problem}") from e
        return self._image_frames(info, camera, start, stop)

    def _image_frames(self, info: EpisodeInfo, camera: str, start: int, stop: int) -> np.ndarray:
        """Frames of an ``image`` feature: PNG / JPEG bytes in the data parquet, decoded with Pillow."""
        from PIL import Image

        key = CAMERA_PREFIX + camera
        *_, table = self._data_file(info.source["data_path"])
        cells = table.column(key).take(info.source["rows"][start:stop]).to_pylist()
        out = []
        for i, cell in enumerate(cells):
            data = cell.get("bytes") if isinstance(cell, dict) else None
            if not data:
                raise EpisodeError(
                    info.path,
                    f"{info.name} {key!r} frame {start + i} holds no image bytes "
                    "(images stored as separate files are not supported)",
                )
            out.append(np.asarray(Image.open(io.BytesIO(data)).convert("RGB")))
        return np.stack(out)

    def close(self) -> None:
        self.videos.close()
        self._data = {}

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_data"] = {}  # big and cheap to reread; a worker reads what it needs
        return state
