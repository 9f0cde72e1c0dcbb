"""The ``act_hdf5`` format: reading and validating ACT-layout HDF5 episodes (:class:`ACTHDF5Reader`).

An episode file holds ``/observations/qpos`` (L, S), ``/action`` (L, A) and one
``/observations/images/<camera>`` (L, H, W, 3) uint8 dataset per camera (``/observations/qvel`` is
written by ``collect`` but not needed for training).
:func:`maeselect.data.reader.scan_episodes` checks every file of a directory before training starts
through :func:`read_episode`, so a bad file is reported by name instead of surfacing as a wrongly
shaped batch or a crash inside a DataLoader worker.

The low-dimensional arrays (qpos, action) are read into memory while validating (they are small and
their finiteness has to be checked anyway); images stay on disk until the dataset reads them, through
an :class:`H5Pool` whose handles are opened lazily in the process that uses them, because h5py file
handles do not survive ``fork`` into DataLoader workers.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from maeselect.data.reader import DatasetError, EpisodeError, EpisodeInfo, EpisodeReader

__all__ = ["ACTHDF5Reader", "DatasetError", "EpisodeError", "EpisodeInfo", "H5Pool", "list_episodes",
           "read_episode", "read_meta"]

QPOS = "observations/qpos"
ACTION = "action"
IMAGES = "observations/images"
LAYOUT = (
    "ACT layout: /observations/qpos (L, S) float, /action (L, A) float, "
    "/observations/images/<camera> (L, H, W, 3) uint8, all with the same L"
)
CHUNK_CACHE_BYTES = 4 * 2**20
"""HDF5 chunk cache per dataset: holds one 480x640 frame chunk (0.9 MB) with room to spare."""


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


class ACTHDF5Reader(EpisodeReader):
    """The ``act_hdf5`` format: a folder of ``*.hdf5`` episodes (sorted by name) and ``meta.json``."""

    format = "act_hdf5"
    layout = LAYOUT

    def __init__(self, data_dir: str | Path):
        super().__init__(data_dir)
        self.pool = H5Pool()

    def list_episodes(self) -> list[str]:
        return [p.name for p in list_episodes(self.data_dir)]

    def cameras(self) -> list[str]:
        paths = list_episodes(self.data_dir)
        if not paths:
            return []
        try:
            with h5py.File(paths[0], "r") as f:
                group = f.get(IMAGES)
                return sorted(group.keys()) if isinstance(group, h5py.Group) else []
        except Exception as e:
            raise EpisodeError(paths[0], f"cannot be opened as HDF5 to list its cameras: {e}") from e

    def read_episode(self, name: str, cameras: list[str], min_length: int) -> EpisodeInfo:
        return read_episode(self.data_dir / name, cameras, min_length)

    def frames(self, info: EpisodeInfo, camera: str, start: int, stop: int) -> np.ndarray:
        return self.pool.frames(info.path, camera, start, stop)

    def meta(self) -> dict:
        return read_meta(self.data_dir)

    def close(self) -> None:
        self.pool.close()
