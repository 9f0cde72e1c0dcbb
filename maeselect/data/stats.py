"""Per-dimension statistics of qpos and actions over the training episodes, kept in ``stats.json``.

The file has the format :mod:`maeselect.normalize` reads (``{"qpos": {"mean", "std", "min",
"max"}, "action": {...}}``) plus ``count`` (steps used) and ``key``, which identifies what the
statistics were computed from: the training episodes (name, size, modification time) and the camera
set. A data module whose key differs (another split, regenerated files, other cameras) recomputes
and rewrites the file instead of reading stale statistics.
"""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from maeselect.data.reader import EpisodeInfo

STATS_FILE = "stats.json"
VERSION = 1


def compute_stats(qpos: list[np.ndarray], action: list[np.ndarray]) -> dict:
    """Mean, std (population, ddof 0), min and max per dimension over all steps of the given episodes.

    Args:
        qpos: per episode (L_i, S) arrays; action: per episode (L_i, A) arrays.
    """
    out: dict = {}
    for key, arrays in (("qpos", qpos), ("action", action)):
        x = np.concatenate([np.asarray(a, dtype=np.float64) for a in arrays], axis=0)
        out[key] = {
            "mean": x.mean(axis=0).tolist(),
            "std": x.std(axis=0).tolist(),
            "min": x.min(axis=0).tolist(),
            "max": x.max(axis=0).tolist(),
        }
    out["count"] = int(sum(len(a) for a in qpos))
    return out


def stats_key(episodes: list[EpisodeInfo], cameras: list[str]) -> dict:
    """What a set of statistics depends on: the training episodes (name, and size and mtime of the file
    holding each) and the cameras."""
    files = []
    for info in episodes:
        st = info.path.stat()
        files.append([info.name, st.st_size, st.st_mtime_ns])
    return {"version": VERSION, "train_episodes": files, "cameras": list(cameras)}


def write_json_atomic(path: str | Path, obj: dict) -> None:
    """Write ``obj`` as JSON to ``path`` through a temporary file and ``os.replace`` (never half-written)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=1)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_or_compute_stats(data_dir: str | Path, train: list[EpisodeInfo], cameras: list[str]) -> dict:
    """Statistics of the training episodes ``train``: read from ``data_dir/stats.json`` when its key
    matches, else computed and written there (atomically). A read-only data directory only warns."""
    path = Path(data_dir) / STATS_FILE
    key = stats_key(train, cameras)
    if path.exists():
        try:
            saved = json.loads(path.read_text())
            if saved.get("key") == key:
                return saved
        except (OSError, ValueError):
            pass  # unreadable or stale: recompute below
    stats = compute_stats([e.qpos for e in train], [e.action for e in train])
    stats["key"] = key
    try:
        write_json_atomic(path, stats)
    except OSError as e:
        warnings.warn(f"could not write {path} ({e}); statistics are kept in memory only", stacklevel=2)
    return stats
