"""Hand-made ACT-layout episodes whose values encode (episode, t), so tests can check every sample.

Encoding of episode ``ep`` at step ``t`` (frames stored at ``size`` x ``size`` unless ``hw`` is given):

- ``qpos[t] = [ep, t, 100 * ep + t ** 1.5]`` (the last dimension makes statistics non-trivial);
- ``action[t] = [ep, t + 0.5]``;
- frame of camera number ``k`` (position in the file's camera list): channel 0 = ``(t + 50 k) % 256``,
  channel 1 = row index, channel 2 = column index, so a crop's offset can be read from its pixels.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest


def encoded_frames(length: int, camera_number: int, h: int, w: int) -> np.ndarray:
    """(length, h, w, 3) uint8 frames following the encoding above."""
    frames = np.empty((length, h, w, 3), dtype=np.uint8)
    frames[..., 0] = ((np.arange(length) + 50 * camera_number) % 256)[:, None, None]
    frames[..., 1] = (np.arange(h) % 256)[None, :, None]
    frames[..., 2] = (np.arange(w) % 256)[None, None, :]
    return frames


def write_episode(
    path: str | Path,
    ep: int,
    length: int,
    cameras: tuple[str, ...] = ("top", "left"),
    size: int = 16,
    hw: tuple[int, int] | None = None,
    compression: str | None = None,
    drop: tuple[str, ...] = (),
    replace: dict[str, np.ndarray] | None = None,
    attrs: dict | None = None,
) -> Path:
    """Write one encoded episode; ``drop`` removes datasets by key, ``replace`` overrides them by key."""
    path = Path(path)
    h, w = hw if hw is not None else (size, size)
    t = np.arange(length, dtype=np.float64)
    data = {
        "observations/qpos": np.stack([np.full(length, ep), t, 100 * ep + t**1.5], axis=1).astype(np.float32),
        "observations/qvel": np.zeros((length, 3), np.float32),
        "action": np.stack([np.full(length, ep), t + 0.5], axis=1).astype(np.float32),
    }
    for k, cam in enumerate(cameras):
        data[f"observations/images/{cam}"] = encoded_frames(length, k, h, w)
    data.update(replace or {})
    with h5py.File(path, "w") as f:
        f.attrs["sim"] = True
        for key, value in (attrs or {}).items():
            f.attrs[key] = value
        for key, value in data.items():
            if key in drop:
                continue
            image = value.ndim == 4
            f.create_dataset(key, data=value, compression=compression if image else None,
                             chunks=(1, *value.shape[1:]) if image and len(value) else None)
    return path


def write_dataset(directory: str | Path, lengths: list[int], **kwargs) -> Path:
    """Episodes ``episode_000000.hdf5 ...`` with the given lengths in ``directory``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for ep, length in enumerate(lengths):
        write_episode(directory / f"episode_{ep:06d}.hdf5", ep, length, **kwargs)
    return directory


@pytest.fixture
def episodes():
    """The writers, as a namespace: ``episodes.write_episode(...)``, ``episodes.write_dataset(...)``."""
    import types

    return types.SimpleNamespace(write_episode=write_episode, write_dataset=write_dataset,
                                 encoded_frames=encoded_frames)
