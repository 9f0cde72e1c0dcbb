"""Demonstration data: the chunk-pair DataModule over ACT-layout HDF5 episodes or a LeRobot v3.0 dataset
(see ``datamodule`` and ``reader``)."""

from maeselect.data.datamodule import ChunkDataModule, split_episodes
from maeselect.data.dataset import ChunkPairDataset
from maeselect.data.episodes import read_episode
from maeselect.data.reader import DatasetError, EpisodeError, EpisodeInfo, open_reader, scan_episodes
from maeselect.data.stats import compute_stats, load_or_compute_stats

__all__ = [
    "ChunkDataModule",
    "ChunkPairDataset",
    "DatasetError",
    "EpisodeError",
    "EpisodeInfo",
    "compute_stats",
    "load_or_compute_stats",
    "open_reader",
    "read_episode",
    "scan_episodes",
    "split_episodes",
]
