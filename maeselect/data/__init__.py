"""Demonstration data: the chunk-pair DataModule over ACT-layout HDF5 episodes (see ``datamodule``)."""

from maeselect.data.datamodule import ChunkDataModule, split_episodes
from maeselect.data.dataset import ChunkPairDataset
from maeselect.data.episodes import DatasetError, EpisodeError, EpisodeInfo, read_episode, scan_episodes
from maeselect.data.stats import compute_stats, load_or_compute_stats

__all__ = [
    "ChunkDataModule",
    "ChunkPairDataset",
    "DatasetError",
    "EpisodeError",
    "EpisodeInfo",
    "compute_stats",
    "load_or_compute_stats",
    "read_episode",
    "scan_episodes",
    "split_episodes",
]
