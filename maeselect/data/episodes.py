"""Reading and validating ACT-layout HDF5 episodes.

An episode file holds ``/observations/qpos`` (L, S), ``/action`` (L, A) and one
``/observations/images/<camera>`` (L, H, W, 3) uint8 dataset per camera (``/observations/qvel`` is
written by ``collect`` but not needed for training). :func:`scan_episodes` checks every file of a
directory before training starts, so a bad file is reported by name instead of surfacing as a
wrongly shaped batch or a crash inside a DataLoader worker.

The low-dimensional arrays (qpos, action) are read into memory while validating (they are small and
their finiteness has to be checked anyway); images stay on disk until the dataset reads them, through
an :class:`H5Pool` whose handles are opened lazily in the process that uses them, because h5py file
handles do not survive ``fork`` into DataLoader workers.
"""

from __future__ import annotations

import json
import os
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

QPOS = "observations/qpos"
ACTION = "action"
IMAGES = "observations/images"
LAYOUT = (
    "ACT layout: /observations/qpos (L, S) float, /action (L, A) float, "
    "/observations/images/<camera> (L, H, W, 3) uint8, all with the same L"
)
CHUNK_CACHE_BYTES = 4 * 2**20
"""HDF5 chunk cache per dataset: holds one 480x640 frame chunk (0.9 MB) with room to spare."""


class EpisodeError(ValueError):
    """One episode file is unusable. ``path`` names the file, ``problem`` says what is wrong."""

    def __init__(self, path: str | Path, problem: str):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class DatasetError(ValueError):
    """The data directory as a whole is unusable (missing, empty, or holding bad episodes)."""


@dataclass
class EpisodeInfo:
    """What validation learned about one episode.

    - ``qpos``: (L, S) float32 and ``action``: (L, A) float32, held in memory.
    - ``image_shapes``: camera -> (H, W) of the stored frames (may differ from the configured size).
    - ``attrs``: the file's root attributes (``task``, ``seed``, ``success``, ``sim`` when present).
    """

    path: Path
    qpos: np.ndarray
    action: np.ndarray
    image_shapes: dict[str, tuple[int, int]]
    attrs: dict = field(default_factory=dict)

    @property
    def length(self) -> int:
        return int(self.qpos.shape[0])

    @property
    def state_dim(self) -> int:
        return int(self.qpos.shape[1])

    @property
    def action_dim(self) -> int:
        return int(self.action.shape[1])


def list_episodes(data_dir: str | Path) -> list[Path]:
    """The ``*.hdf5`` files of ``data_dir``, sorted by name (the episode order of the data module)."""
    return sorted(p for p in Path(data_dir).glob("*.hdf5") if p.is_file())


def read_meta(data_dir: str | Path) -> dict:
    """``data_dir/meta.json`` written by ``collect``, or ``{}`` when there is none (a user's rig)."""
    path = Path(data_dir) / "meta.json"
    if not path.exists():
        return {}
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DatasetError(f"{path}: unreadable meta.json ({e}); expected the JSON written by collect") from e
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: meta.json holds a {type(meta).__name__}; expected a JSON object")
    return meta


def _dataset(f: h5py.File, path: Path, key: str) -> h5py.Dataset:
    if key not in f:
        raise EpisodeError(path, f"lacks dataset '/{key}'; expected {LAYOUT}")
    obj = f[key]
    if not isinstance(obj, h5py.Dataset):
        raise EpisodeError(path, f"'/{key}' is a {type(obj).__name__}, not a dataset; expected {LAYOUT}")
    return obj


def _low_dim(ds: h5py.Dataset, path: Path, key: str) -> np.ndarray:
    if ds.ndim != 2:
        raise EpisodeError(path, f"'/{key}' has shape {ds.shape}; expected (L, D) with one row a step")
    if ds.dtype.kind not in "fiu":
        raise EpisodeError(path, f"'/{key}' has dtype {ds.dtype}; expected a real numeric dtype (float32)")
    if ds.shape[1] == 0:
        raise EpisodeError(path, f"'/{key}' has shape {ds.shape}: zero dimensions a step")
    values = np.asarray(ds[()], dtype=np.float64)
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        steps = np.flatnonzero(bad)
        raise EpisodeError(
            path,
            f"'/{key}' holds NaN or inf at {len(steps)} step(s) (first: {steps[:5].tolist()}); "
            "expected finite values",
        )
    return values.astype(np.float32)


def read_episode(path: str | Path, cameras: list[str], min_length: int) -> EpisodeInfo:
    """Validate one episode file and read its low-dimensional arrays.

    Checks: the file opens as HDF5; qpos, action and every camera of ``cameras`` exist with the
    expected ranks and dtypes; all have the same length ``L >= min_length``; qpos and action are
    finite; the first and last frame of every camera can be read (which catches truncated files).

    Raises:
        EpisodeError: naming the file and the problem, for any of the above.
    """
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except Exception as e:  # h5py raises OSError, but corrupt superblocks can give others
        raise EpisodeError(path, f"cannot be opened as HDF5 (truncated or corrupt file?): {e}") from e
    try:
        with f:
            return _read_open_episode(f, path, list(cameras), min_length)
    except EpisodeError:
        raise
    except Exception as e:  # a damaged file fails in h5py in many ways; name the file, keep the cause
        raise EpisodeError(path, f"unreadable ({type(e).__name__}: {e}); the file may be truncated") from e


def _read_open_episode(f: h5py.File, path: Path, cameras: list[str], min_length: int) -> EpisodeInfo:
    qpos_ds = _dataset(f, path, QPOS)
    action_ds = _dataset(f, path, ACTION)
    if IMAGES not in f or not isinstance(f[IMAGES], h5py.Group):
        raise EpisodeError(path, f"lacks the group '/{IMAGES}'; expected cameras {cameras} under it")
    present = sorted(f[IMAGES].keys())
    missing = [c for c in cameras if c not in present]
    if missing:
        raise EpisodeError(
            path,
            f"lacks camera(s) {missing} (under '/{IMAGES}'); the file has cameras {present}, "
            f"the data module is configured with cameras {cameras}",
        )
    images = {c: _dataset(f, path, f"{IMAGES}/{c}") for c in cameras}
    for c, ds in images.items():
        if ds.ndim != 4 or ds.shape[-1] != 3 or ds.dtype != np.uint8:
            raise EpisodeError(
                path,
                f"'/{IMAGES}/{c}' has shape {ds.shape} and dtype {ds.dtype}; expected (L, H, W, 3) uint8",
            )
        if ds.shape[1] == 0 or ds.shape[2] == 0:
            raise EpisodeError(path, f"'/{IMAGES}/{c}' has empty frames of shape {ds.shape[1:]}")
    lengths = {QPOS: qpos_ds.shape[0], ACTION: action_ds.shape[0]}
    lengths.update({f"{IMAGES}/{c}": ds.shape[0] for c, ds in images.items()})
    if len(set(lengths.values())) != 1:
        listed = ", ".join(f"/{k} {n}" for k, n in lengths.items())
        raise EpisodeError(path, f"lengths differ ({listed}); expected the same number of steps everywhere")
    length = qpos_ds.shape[0]
    if length < min_length:
        raise EpisodeError(
            path, f"has {length} steps; expected at least {min_length} (two chunks of chunk_size steps)"
        )
    qpos = _low_dim(qpos_ds, path, QPOS)
    action = _low_dim(action_ds, path, ACTION)
    for ds in images.values():
        # Reading both ends touches the last allocated chunk, which is what truncation loses.
        ds[0]
        ds[length - 1]
    attrs = {k: _plain(v) for k, v in f.attrs.items()}
    shapes = {c: (int(ds.shape[1]), int(ds.shape[2])) for c, ds in images.items()}
    return EpisodeInfo(path=path, qpos=qpos, action=action, image_shapes=shapes, attrs=attrs)


def _plain(value):
    """HDF5 attribute -> JSON-friendly Python value."""
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def scan_episodes(
    data_dir: str | Path, cameras: list[str], min_length: int, skip_bad: bool = False, progress: bool = False
) -> list[EpisodeInfo]:
    """Validate every ``*.hdf5`` of ``data_dir`` (sorted) and return the usable episodes.

    Episodes must also agree on state and action dimensions (a batch cannot mix them): those that
    differ from the most common pair are bad. With ``skip_bad`` bad episodes are dropped with a
    warning naming each; otherwise all problems are collected and raised together.

    Raises:
        DatasetError: the directory is missing or holds no episodes, some episodes are bad (and
            ``skip_bad`` is off), or no usable episode is left.
    """
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise DatasetError(f"data_dir {data_dir} does not exist (or is not a directory)")
    paths = list_episodes(data_dir)
    if not paths:
        found = sorted(p.name for p in data_dir.iterdir())[:10]
        raise DatasetError(
            f"data_dir {data_dir} contains no *.hdf5 episode files (found {found}); expected {LAYOUT}"
        )
    infos: list[EpisodeInfo] = []
    errors: list[EpisodeError] = []
    iterator = paths
    if progress:
        from tqdm import tqdm

        iterator = tqdm(paths, desc=f"validating {data_dir.name}", unit="episode", leave=False)
    for path in iterator:
        try:
            infos.append(read_episode(path, cameras, min_length))
        except EpisodeError as e:
            errors.append(e)
    if infos:
        dims = Counter((e.state_dim, e.action_dim) for e in infos)
        (state_dim, action_dim), count = dims.most_common(1)[0]
        example = next(e.path.name for e in infos if (e.state_dim, e.action_dim) == (state_dim, action_dim))
        for info in [e for e in infos if (e.state_dim, e.action_dim) != (state_dim, action_dim)]:
            infos.remove(info)
            errors.append(EpisodeError(
                info.path,
                f"has state_dim {info.state_dim} and action_dim {info.action_dim}; expected {state_dim} and "
                f"{action_dim} like {count} other episode(s) (e.g. {example})",
            ))
        errors.sort(key=lambda e: e.path)
    if errors and skip_bad:
        for e in errors:
            warnings.warn(f"skipping bad episode {e}", stacklevel=2)
    elif errors:
        listed = "\n".join(f"  - {e}" for e in errors)
        raise DatasetError(
            f"{len(errors)} of {len(paths)} episode(s) in {data_dir} are unusable:\n{listed}\n"
            "Fix or remove them, or set skip_bad_episodes=True to train on the rest."
        )
    if not infos:
        raise DatasetError(f"no usable episode left in {data_dir} after skipping {len(errors)} bad one(s)")
    return infos


class H5Pool:
    """Read-only h5py handles, one per file, opened lazily by the process that reads.

    A pool copied into a forked DataLoader worker notices the new process id and starts empty
    instead of reusing the parent's handles; pickling (spawn) drops the handles too.
    """

    def __init__(self) -> None:
        self._pid = os.getpid()
        self._files: dict[Path, h5py.File] = {}
        self._datasets: dict[tuple[Path, str], h5py.Dataset] = {}

    def get(self, path: Path) -> h5py.File:
        if self._pid != os.getpid():
            # Inherited handles belong to the parent's HDF5 state; forget them without closing.
            self._files, self._datasets = {}, {}
            self._pid = os.getpid()
        f = self._files.get(path)
        if f is None:
            try:
                f = h5py.File(path, "r", rdcc_nbytes=CHUNK_CACHE_BYTES)
            except Exception as e:
                raise EpisodeError(path, f"cannot be opened as HDF5 (changed since validation?): {e}") from e
            self._files[path] = f
        return f

    def frames(self, path: Path, camera: str, start: int, stop: int) -> np.ndarray:
        """Frames ``start:stop`` of ``camera``: (stop - start, H, W, 3) uint8."""
        try:
            ds = self._datasets.get((path, camera)) if self._pid == os.getpid() else None
            if ds is None:
                # The path lookup costs ~10x the read of a 96x96 frame: resolve each dataset once.
                ds = self._datasets[(path, camera)] = self.get(path)[f"{IMAGES}/{camera}"]
            return ds[start:stop]
        except EpisodeError:
            raise
        except Exception as e:
            raise EpisodeError(
                path, f"cannot read frames {start}:{stop} of camera {camera!r} ({type(e).__name__}: {e})"
            ) from e

    def close(self) -> None:
        if self._pid == os.getpid():
            for f in self._files.values():
                f.close()
        self._files, self._datasets = {}, {}

    def __getstate__(self) -> dict:
        return {}

    def __setstate__(self, state: dict) -> None:
        self.__init__()
