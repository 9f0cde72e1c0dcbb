"""The chunk-pair dataset: samples ``(D_t, D_{t+T})`` of one demonstration (Algorithm 1, line 1).

Sample index. With ``pairs`` every ``(episode, t)`` with ``0 <= t <= L - T - 1`` is a sample, so
the second chunk starts at ``t + T <= L - 1``, inside the episode (its actions may run past the end);
without ``pairs`` every ``0 <= t <= L - 1`` is. A chunk ``a_{t:t+T-1}`` that runs past the last step
repeats the last action and marks those rows ``is_pad`` (as ACT does).

Images come either from a RAM cache (``images[episode]``: (L, V, 3, S, S) uint8, already fitted to
``image_size`` by :func:`maeselect.data.transforms.fit_frames`) or are read per sample through the
format's :class:`~maeselect.data.reader.EpisodeReader` and fitted on the fly. Nothing here depends
on the format the episodes are stored in.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from maeselect.data.reader import EpisodeInfo, EpisodeReader
from maeselect.data.transforms import crop, crop_offsets, fit_frames


def load_episode_images(
    info: EpisodeInfo,
    cameras: list[str],
    image_size: int,
    square_crop: bool,
    reader: EpisodeReader,
    block: int = 64,
) -> np.ndarray:
    """All frames of ``info`` for ``cameras``, fitted: (L, V, 3, image_size, image_size) uint8.

    Reads ``block`` frames at a time so a 480x640 episode never sits in memory unfitted.
    """
    out = np.empty((info.length, len(cameras), 3, image_size, image_size), dtype=np.uint8)
    for v, cam in enumerate(cameras):
        for start in range(0, info.length, block):
            stop = min(start + block, info.length)
            out[start:stop, v] = fit_frames(reader.frames(info, cam, start, stop), image_size, square_crop)
    return out


class ChunkPairDataset(Dataset):
    """Chunk samples of a list of validated episodes, as dicts of :class:`~maeselect.contract.ChunkBatch`
    keys without the batch dimension.

    Args:
        episodes: the validated episodes this dataset draws from (for example the training split).
        reader: the format's reader the episodes came from (reads frames not in ``images``).
        episode_ids: their indices in the data module's episode list (the ``episode`` field).
        cameras: view order V.
        chunk_size: T.
        image_size: side S of the fitted frames.
        crop_size: side of the crop (``None`` = no crop).
        random_crop: random crop (training) instead of centre crop (validation).
        pairs: also return the chunk at ``t + T`` (``next_*`` keys).
        square_crop: passed to :func:`~maeselect.data.transforms.fit_frames`.
        images: RAM cache ``episode id -> (L, V, 3, S, S) uint8``; episodes not in it are read from disk.
    """

    def __init__(
        self,
        episodes: list[EpisodeInfo],
        episode_ids: list[int],
        reader: EpisodeReader,
        cameras: list[str],
        chunk_size: int,
        image_size: int,
        crop_size: int | None = None,
        random_crop: bool = False,
        pairs: bool = True,
        square_crop: bool = True,
        images: dict[int, np.ndarray] | None = None,
    ):
        if len(episodes) != len(episode_ids):
            raise ValueError("episodes and episode_ids differ in length")
        self.episodes = list(episodes)
        self.episode_ids = list(episode_ids)
        self.cameras = list(cameras)
        self.chunk_size = chunk_size
        self.image_size = image_size
        self.crop_size = crop_size
        self.random_crop = random_crop
        self.pairs = pairs
        self.square_crop = square_crop
        self.images = images if images is not None else {}
        self.reader = reader
        rows = []
        for pos, info in enumerate(self.episodes):
            n_t = info.length - chunk_size if pairs else info.length
            if n_t <= 0:
                raise ValueError(f"{info.path}: {info.length} steps leave no chunk of {chunk_size} to sample")
            rows.append(np.stack([np.full(n_t, pos), np.arange(n_t)], axis=1))
        self.index = np.concatenate(rows, axis=0).astype(np.int64) if rows else np.zeros((0, 2), np.int64)
        """(N, 2): episode position in ``episodes`` and start time t of every sample."""

    def __len__(self) -> int:
        return len(self.index)

    def _frames(self, pos: int, t: int) -> np.ndarray:
        """All views at step ``t`` of episode ``pos``: (V, 3, S, S) uint8."""
        cached = self.images.get(self.episode_ids[pos])
        if cached is not None:
            return cached[t]
        info = self.episodes[pos]
        views = [fit_frames(self.reader.frames(info, c, t, t + 1), self.image_size, self.square_crop)[0]
                 for c in self.cameras]
        return np.stack(views)

    def _chunk(self, action: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
        """``a_{t:t+T-1}`` (T, A) with rows past the end repeating the last action, and is_pad (T,)."""
        steps = np.arange(t, t + self.chunk_size)
        is_pad = steps >= len(action)
        return action[np.minimum(steps, len(action) - 1)], is_pad

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, torch.Tensor]:
        """Sample ``key``: an index, or ``(index, sample_seed)`` from
        :class:`~maeselect.data.sampler.EpochShuffleSampler` (the random crop is then drawn from the
        seed, not from the worker's RNG, so it is the same with any number of workers and after a resume)."""
        i, sample_seed = key if isinstance(key, tuple | list) else (key, None)
        pos, t = (int(x) for x in self.index[i])
        info = self.episodes[pos]
        times = [t, t + self.chunk_size] if self.pairs else [t]
        frames = [self._frames(pos, s) for s in times]
        if self.crop_size is not None:
            # One window for every view and both chunks: the views of a sample stay registered.
            gen = torch.Generator().manual_seed(int(sample_seed)) if sample_seed is not None else None
            top, left = crop_offsets(self.image_size, self.crop_size, self.random_crop, generator=gen)
            frames = [crop(f, top, left, self.crop_size) for f in frames]
        sample: dict[str, torch.Tensor] = {}
        for prefix, s, f in zip(("", "next_"), times, frames, strict=False):
            actions, is_pad = self._chunk(info.action, s)
            sample[f"{prefix}images"] = torch.from_numpy(np.array(f))  # a copy: never alias the cache
            sample[f"{prefix}qpos"] = torch.from_numpy(info.qpos[s].copy())
            sample[f"{prefix}actions"] = torch.from_numpy(actions)
            sample[f"{prefix}is_pad"] = torch.from_numpy(is_pad)
        sample["episode"] = torch.tensor(self.episode_ids[pos], dtype=torch.int64)
        sample["t"] = torch.tensor(t, dtype=torch.int64)
        return sample

    def close(self) -> None:
        self.reader.close()
