"""Episode files in ACT's HDF5 layout: atomic writing, reading back, and verification.

One file per episode, ``episode_XXXXXX.hdf5`` named by the seed it was collected from::

    /observations/qpos             (L, S) float32   joint state before each action
    /observations/qvel             (L, S) float32
    /observations/images/<camera>  (L, H, W, 3) uint8, chunked one frame a chunk
    /action                        (L, A) float32   absolute joint targets
    attrs: sim=True, task, seed, success, max_reward

Files are written to a hidden temporary name in the same folder and renamed into place, so a killed
writer never leaves a half-written ``episode_*.hdf5``; :func:`clean_temp_files` removes the leftovers.
Writing is byte-for-byte deterministic (no HDF5 timestamps), so reruns can be compared by checksum.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

EPISODE_GLOB = "episode_*.hdf5"
TMP_PREFIX = ".tmp-"
COMPRESSIONS = (None, "lzf", "gzip")
_EPISODE_RE = re.compile(r"^episode_(\d+)\.hdf5$")
_GZIP_LEVEL = 4


class EpisodeError(ValueError):
    """An episode file that cannot be read or does not have the expected layout."""


@dataclass
class Episode:
    """One recorded demonstration. ``L`` steps, ``S`` state dim, ``A`` action dim.

    - ``qpos``, ``qvel``: (L, S) float32, the observation before action ``t``.
    - ``action``: (L, A) float32.
    - ``images``: camera -> (L, H, W, 3) uint8.
    - ``attrs``: root attributes (``sim``, ``task``, ``seed``, ``success``, ``max_reward``).
    """

    qpos: np.ndarray
    qvel: np.ndarray
    action: np.ndarray
    images: dict[str, np.ndarray]
    attrs: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.action)


def episode_path(out_dir: str | Path, seed: int) -> Path:
    """Path of the episode collected from ``seed``."""
    return Path(out_dir) / f"episode_{seed:06d}.hdf5"


def seed_of(path: str | Path) -> int | None:
    """The seed encoded in an episode file name, or None for any other name."""
    m = _EPISODE_RE.match(Path(path).name)
    return int(m.group(1)) if m else None


def episode_files(out_dir: str | Path) -> dict[int, Path]:
    """Episode files in ``out_dir`` by seed (temporary files are never included)."""
    found = {}
    for p in Path(out_dir).glob(EPISODE_GLOB):
        seed = seed_of(p)
        if seed is not None:
            found[seed] = p
    return dict(sorted(found.items()))


def temp_path(final: str | Path) -> Path:
    """A hidden temporary name beside ``final``, unique to this process."""
    final = Path(final)
    return final.with_name(f"{TMP_PREFIX}{final.name}.{os.getpid()}")


def _fsync_dir(folder: Path) -> None:
    # Makes the rename itself durable; best effort on filesystems that refuse directory fds.
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def commit(tmp: str | Path, final: str | Path) -> None:
    """Atomically move a finished temporary file to its final name."""
    os.replace(tmp, final)
    _fsync_dir(Path(final).parent)


def write_episode_tmp(final: str | Path, episode: Episode, compression: str | None = None) -> Path:
    """Write ``episode`` to a temporary file beside ``final`` and return its path (not yet committed)."""
    if compression not in COMPRESSIONS:
        raise ValueError(f"unknown compression {compression!r}; valid: {COMPRESSIONS}")
    tmp = temp_path(final)
    opts = {}
    if compression == "gzip":
        opts = {"compression": "gzip", "compression_opts": _GZIP_LEVEL}
    elif compression == "lzf":
        opts = {"compression": "lzf"}
    try:
        # track_times=False (and a fixed libver) keeps the bytes identical across reruns and workers.
        with h5py.File(tmp, "w", libver=("earliest", "v110"), track_order=False) as f:
            for key, value in episode.attrs.items():
                f.attrs[key] = value
            obs = f.create_group("observations")
            obs.create_dataset("qpos", data=np.asarray(episode.qpos, np.float32), track_times=False)
            obs.create_dataset("qvel", data=np.asarray(episode.qvel, np.float32), track_times=False)
            images = obs.create_group("images")
            for cam in sorted(episode.images):
                frames = np.asarray(episode.images[cam])
                if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
                    raise EpisodeError(f"images of camera {cam!r}: expected (L,H,W,3) uint8, "
                                       f"got {frames.shape} {frames.dtype}")
                images.create_dataset(cam, data=frames, chunks=(1, *frames.shape[1:]), track_times=False,
                                      **opts)
            f.create_dataset("action", data=np.asarray(episode.action, np.float32), track_times=False)
            f.flush()
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return tmp


def write_episode(path: str | Path, episode: Episode, compression: str | None = None) -> Path:
    """Write ``episode`` atomically to ``path`` (temporary file, then rename)."""
    tmp = write_episode_tmp(path, episode, compression)
    commit(tmp, path)
    return Path(path)


def _attr(value):
    """HDF5 attribute -> plain Python value (numpy scalars, bytes)."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def read_episode(path: str | Path, cameras: list[str] | None = None) -> Episode:
    """Read an episode file whole (``cameras`` restricts the images read)."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            available = sorted(f["observations/images"].keys())
            cams = available if cameras is None else list(cameras)
            missing = [c for c in cams if c not in available]
            if missing:
                raise EpisodeError(f"{path}: no images of camera(s) {missing}; the file has {available}")
            return Episode(
                qpos=f["observations/qpos"][()],
                qvel=f["observations/qvel"][()],
                action=f["action"][()],
                images={c: f[f"observations/images/{c}"][()] for c in cams},
                attrs={k: _attr(v) for k, v in f.attrs.items()},
            )
    except (OSError, KeyError) as e:
        raise EpisodeError(f"{path}: not a readable episode file ({e})") from e


def read_episode_attrs(path: str | Path) -> dict:
    """The root attributes of an episode file, as plain Python values."""
    with h5py.File(path, "r") as f:
        return {k: _attr(v) for k, v in f.attrs.items()}


def verify_episode(
    path: str | Path,
    task: str | None = None,
    cameras: list[str] | None = None,
    image_size: int | None = None,
    state_dim: int | None = None,
    action_dim: int | None = None,
) -> list[str]:
    """Check an episode file's layout (and, when given, its settings). Returns the problems found.

    Reads only shapes, dtypes and attributes, never the frames, so checking a folder is fast.
    An empty list means the file is a complete episode of the expected kind.
    """
    path = Path(path)
    problems: list[str] = []
    try:
        with h5py.File(path, "r") as f:
            for key in ("observations/qpos", "observations/qvel", "action", "observations/images"):
                if key not in f:
                    problems.append(f"missing /{key}")
            if problems:
                return problems
            qpos, qvel, action = f["observations/qpos"], f["observations/qvel"], f["action"]
            length = action.shape[0] if action.ndim == 2 else -1
            if action.ndim != 2 or length < 1:
                problems.append(f"/action has shape {action.shape}; expected (L, A)")
            elif action_dim is not None and action.shape[1] != action_dim:
                problems.append(f"/action has {action.shape[1]} columns; expected {action_dim}")
            for name, ds in (("qpos", qpos), ("qvel", qvel)):
                if ds.ndim != 2 or ds.shape[0] != length:
                    problems.append(f"/observations/{name} has shape {ds.shape}; expected ({length}, S)")
                elif state_dim is not None and ds.shape[1] != state_dim:
                    problems.append(f"/observations/{name} has {ds.shape[1]} columns; expected {state_dim}")
            images = f["observations/images"]
            found = sorted(images.keys())
            if cameras is not None and found != sorted(cameras):
                problems.append(f"cameras {found}; expected {sorted(cameras)}")
            for cam in found:
                ds = images[cam]
                if ds.dtype != np.uint8 or ds.ndim != 4 or ds.shape[0] != length or ds.shape[-1] != 3:
                    problems.append(f"/observations/images/{cam} is {ds.shape} {ds.dtype}; "
                                    f"expected ({length}, H, W, 3) uint8")
                elif image_size is not None and ds.shape[1:3] != (image_size, image_size):
                    problems.append(f"/observations/images/{cam} frames are {ds.shape[1]}x{ds.shape[2]}; "
                                    f"expected {image_size}x{image_size}")
            for key in ("sim", "task", "seed", "success"):
                if key not in f.attrs:
                    problems.append(f"missing attribute {key!r}")
            if task is not None and "task" in f.attrs and _attr(f.attrs["task"]) != task:
                problems.append(f"attribute task={_attr(f.attrs['task'])!r}; expected {task!r}")
            name_seed = seed_of(path)
            if name_seed is not None and "seed" in f.attrs and _attr(f.attrs["seed"]) != name_seed:
                problems.append(f"attribute seed={_attr(f.attrs['seed'])} but the file name says {name_seed}")
    except OSError as e:
        problems.append(f"not a readable HDF5 file ({e})")
    return problems


def episode_settings(path: str | Path) -> dict:
    """The collection settings an episode file implies: task, cameras, image_size (for folders
    whose meta.json was lost)."""
    with h5py.File(path, "r") as f:
        images = f["observations/images"]
        cams = sorted(images.keys())
        size = int(images[cams[0]].shape[1]) if cams else None
        return {"task": _attr(f.attrs.get("task")), "cameras": cams, "image_size": size}


def clean_temp_files(out_dir: str | Path) -> list[Path]:
    """Remove temporary files left in ``out_dir`` by an interrupted writer; return what was removed."""
    removed = []
    for p in Path(out_dir).glob(f"{TMP_PREFIX}*"):
        try:
            p.unlink()
            removed.append(p)
        except FileNotFoundError:
            pass
    return removed


def write_json_atomic(path: str | Path, obj) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        with open(tmp, "w") as fh:
            json.dump(obj, fh, indent=2, sort_keys=False)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        commit(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
