"""One interface over every on-disk episode format, so the rest of ``maeselect.data`` is format-blind.

A format is one file under ``maeselect/data/`` with an :class:`EpisodeReader` subclass, registered in
:data:`FORMATS` by name:

- ``act_hdf5`` (:mod:`maeselect.data.episodes`): a folder of ACT-layout ``episode_*.hdf5`` files;
- ``lerobot`` (:mod:`maeselect.data.lerobot`): a LeRobot v3.0 dataset (``meta/info.json``, parquet
  and one mp4 per camera).

The chunk-pair dataset, the statistics and the RAM cache see only :class:`EpisodeInfo` (the
validated low-dimensional arrays of one episode) and :meth:`EpisodeReader.frames` (its images).
:func:`open_reader` picks the format from the ``format`` option or, with ``auto``, from what the
folder holds (:func:`detect_format`).
"""

from __future__ import annotations

import importlib
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMATS = {
    "act_hdf5": "maeselect.data.episodes:ACTHDF5Reader",
    "lerobot": "maeselect.data.lerobot:LeRobotReader",
}
"""Format name -> ``module:class`` of its reader (imported only when used)."""
FORMAT_CHOICES = ("auto", *FORMATS)


class EpisodeError(ValueError):
    """One episode (or the file holding it) is unusable. ``path`` names the file, ``problem`` says why."""

    def __init__(self, path: str | Path, problem: str):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class DatasetError(ValueError):
    """The data directory as a whole is unusable (missing, empty, or holding bad episodes)."""


@dataclass
class EpisodeInfo:
    """What validation learned about one episode.

    - ``path``: the file holding the episode (for LeRobot, the data parquet shared by many episodes).
    - ``qpos``: (L, S) float32 and ``action``: (L, A) float32, held in memory.
    - ``image_shapes``: camera -> (H, W) of the stored frames (may differ from the configured size).
    - ``attrs``: per-episode metadata (``task``, ``seed``, ``success`` when the format has them).
    - ``name``: the episode's identity within its dataset (the HDF5 file name, ``episode_000003``).
    - ``source``: what the reader needs to find the episode's frames (format-specific).
    """

    path: Path
    qpos: np.ndarray
    action: np.ndarray
    image_shapes: dict[str, tuple[int, int]]
    attrs: dict = field(default_factory=dict)
    name: str = ""
    source: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if not self.name:
            self.name = Path(self.path).name

    @property
    def length(self) -> int:
        return int(self.qpos.shape[0])

    @property
    def state_dim(self) -> int:
        return int(self.qpos.shape[1])

    @property
    def action_dim(self) -> int:
        return int(self.action.shape[1])


class EpisodeReader:
    """Reads one dataset folder of one format. Subclasses implement the five methods below.

    A reader is created in the main process and pickled into DataLoader workers: open file handles
    must be created lazily in the process that reads (and dropped by ``__getstate__``).
    """

    format: str = ""
    layout: str = ""
    """One sentence a user can fix their data by (quoted in errors)."""

    def __init__(self, data_dir: str | Path):
        self.data_dir = Path(data_dir)

    def list_episodes(self) -> list[str]:
        """Names of the episodes present, in episode order (cheap: no validation)."""
        raise NotImplementedError

    def cameras(self) -> list[str]:
        """The camera names the dataset offers (sorted as the format lists them)."""
        raise NotImplementedError

    def read_episode(self, name: str, cameras: list[str], min_length: int) -> EpisodeInfo:
        """Validate episode ``name`` for ``cameras`` and read its low-dimensional arrays.

        Raises:
            EpisodeError: naming the file and the problem.
        """
        raise NotImplementedError

    def frames(self, info: EpisodeInfo, camera: str, start: int, stop: int) -> np.ndarray:
        """Frames ``start:stop`` of ``camera`` in episode ``info``: (stop - start, H, W, 3) uint8."""
        raise NotImplementedError

    def meta(self) -> dict:
        """Dataset-level facts: ``fps``, and ``task``, ``image_size``, ``complete``, ``seeds`` when known."""
        return {}

    def close(self) -> None:
        """Drop open handles (the reader stays usable: handles reopen lazily)."""

    def __enter__(self) -> EpisodeReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def detect_format(data_dir: str | Path) -> str | None:
    """``lerobot`` when ``data_dir/meta/info.json`` exists, ``act_hdf5`` when it holds ``*.hdf5``, else
    None."""
    data_dir = Path(data_dir)
    if (data_dir / "meta" / "info.json").is_file():
        return "lerobot"
    if any(p.is_file() for p in data_dir.glob("*.hdf5")):
        return "act_hdf5"
    return None


def reader_class(fmt: str) -> type[EpisodeReader]:
    if fmt not in FORMATS:
        raise ValueError(f"data format {fmt!r} is not one of {list(FORMAT_CHOICES)}")
    module, name = FORMATS[fmt].split(":")
    return getattr(importlib.import_module(module), name)


def open_reader(data_dir: str | Path, fmt: str = "auto") -> EpisodeReader:
    """The reader of ``data_dir`` in format ``fmt`` (``auto``: :func:`detect_format`, ACT HDF5 when empty).

    Raises:
        ValueError: ``fmt`` is not a known format.
    """
    if fmt not in FORMAT_CHOICES:
        raise ValueError(f"data format {fmt!r} is not one of {list(FORMAT_CHOICES)}")
    if fmt == "auto":
        fmt = detect_format(data_dir) or "act_hdf5"
    return reader_class(fmt)(data_dir)


def scan_episodes(
    reader: EpisodeReader,
    cameras: list[str],
    min_length: int,
    skip_bad: bool = False,
    progress: bool = False,
) -> list[EpisodeInfo]:
    """Validate every episode of ``reader`` (in episode order) and return the usable ones.

    Episodes must also agree on state and action dimensions (a batch cannot mix them): those that
    differ from the most common pair are bad. With ``skip_bad`` bad episodes are dropped with a
    warning naming each; otherwise all problems are collected and raised together.

    Raises:
        DatasetError: no episodes, some episodes are bad (and ``skip_bad`` is off), or none is left.
    """
    data_dir = reader.data_dir
    if not data_dir.is_dir():
        raise DatasetError(f"data_dir {data_dir} does not exist (or is not a directory)")
    names = reader.list_episodes()
    if not names:
        found = sorted(p.name for p in data_dir.iterdir())[:10]
        raise DatasetError(f"data_dir {data_dir} holds no episodes (found {found}); expected {reader.layout}")
    infos: list[EpisodeInfo] = []
    errors: list[EpisodeError] = []
    iterator = names
    if progress:
        from tqdm import tqdm

        iterator = tqdm(names, desc=f"validating {data_dir.name}", unit="episode", leave=False)
    for name in iterator:
        try:
            infos.append(reader.read_episode(name, cameras, min_length))
        except EpisodeError as e:
            errors.append(e)
    if infos:
        dims = Counter((e.state_dim, e.action_dim) for e in infos)
        (state_dim, action_dim), count = dims.most_common(1)[0]
        example = next(e.name for e in infos if (e.state_dim, e.action_dim) == (state_dim, action_dim))
        for info in [e for e in infos if (e.state_dim, e.action_dim) != (state_dim, action_dim)]:
            infos.remove(info)
            errors.append(EpisodeError(
                info.path,
                f"{_which(info)}has state_dim {info.state_dim} and action_dim {info.action_dim}; expected "
                f"{state_dim} and {action_dim} like {count} other episode(s) (e.g. {example})",
            ))
        errors.sort(key=lambda e: str(e))
    if errors and skip_bad:
        for e in errors:
            warnings.warn(f"skipping bad episode {e}", stacklevel=2)
    elif errors:
        listed = "\n".join(f"  - {e}" for e in errors)
        raise DatasetError(
            f"{len(errors)} of {len(names)} episode(s) in {data_dir} are unusable:\n{listed}\n"
            "Fix or remove them, or set skip_bad_episodes=True to train on the rest."
        )
    if not infos:
        raise DatasetError(f"no usable episode left in {data_dir} after skipping {len(errors)} bad one(s)")
    return infos


def _which(info: EpisodeInfo) -> str:
    """``"episode_000003 "`` when the file holds several episodes, else nothing (the path says it)."""
    return "" if info.name == info.path.name else f"{info.name} "
