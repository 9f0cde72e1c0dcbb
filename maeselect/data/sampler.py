"""The training order: a function of ``(seed, epoch)`` only, so a resumed run sees the same batches.

torch's ``RandomSampler`` draws its permutation from the global RNG, and random crops come from the
RNG of each DataLoader worker; neither survives a restart exactly (persistent workers keep their
streams across epochs, a resumed run starts fresh ones). :class:`EpochShuffleSampler` instead draws
the permutation *and one augmentation seed per sample* from ``numpy.random.default_rng([seed,
epoch])`` and yields ``(index, sample_seed)`` pairs; :class:`~maeselect.data.dataset.ChunkPairDataset`
draws the sample's crop from its seed. Batches are then the same with 0 or N workers, and before
and after a resume.

The epoch is counted by the sampler itself (one per pass) and saved by the data module in
checkpoints. Lightning's ``set_epoch`` is not used: on resume Lightning creates the first iterator
(and prefetches a batch) before it calls ``set_epoch``, so that batch would come from epoch 0's order.

Under DDP the sampler shards like ``DistributedSampler`` (same permutation on every rank, rank ``r``
takes every ``world``-th index from ``r``, padded by repetition to equal lengths); being a
``DistributedSampler``, Lightning leaves it in place instead of wrapping it.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sized

import numpy as np
from torch.utils.data import DistributedSampler


class EpochShuffleSampler(DistributedSampler):
    """Shuffled ``(index, sample_seed)`` pairs from ``(seed, epoch)``.

    Args:
        dataset: anything with ``len()``.
        seed: the run's seed (``seed_everything``'s).
        epoch: the epoch of the next pass (a resumed run passes the saved one).
        num_replicas, rank: the DDP world size and this process's rank (1 and 0 without DDP).
    """

    def __init__(self, dataset: Sized, seed: int, epoch: int = 0, num_replicas: int = 1, rank: int = 0):
        if not 0 <= rank < num_replicas:
            raise ValueError(f"rank {rank} is not in [0, num_replicas={num_replicas})")
        # No super().__init__: it would ask torch.distributed for the world when it is not given.
        self.dataset = dataset
        self.num_replicas = num_replicas
        self.rank = rank
        self.seed = int(seed)
        self.epoch = int(epoch)
        self.shuffle = True
        self.drop_last = False
        self.num_samples = math.ceil(len(dataset) / num_replicas)
        self.total_size = self.num_samples * num_replicas

    def order(self, epoch: int) -> list[tuple[int, int]]:
        """This rank's ``(index, sample_seed)`` pairs of pass ``epoch``."""
        n = len(self.dataset)
        if n == 0:
            return []
        rng = np.random.default_rng([self.seed, epoch])
        perm = rng.permutation(n)
        seeds = rng.integers(0, 2**63 - 1, size=n, dtype=np.int64)
        picks = np.resize(perm, self.total_size)[self.rank :: self.num_replicas]
        return [(int(i), int(seeds[i])) for i in picks]

    def __iter__(self) -> Iterator[tuple[int, int]]:
        epoch = self.epoch
        self.epoch += 1  # counted when the pass starts, as a checkpoint at the epoch's end expects
        return iter(self.order(epoch))

    def __len__(self) -> int:
        return self.num_samples

    def set_epoch(self, epoch: int) -> None:
        """Ignored: the sampler counts its passes itself (see the module docstring)."""


class FixedOrderSampler(EpochShuffleSampler):
    """The same shuffled order on every pass: the validation order.

    Validation is usually cut short (``limit_val_batches``), and the chunk index is episode-major, so
    an unshuffled loader would measure only the first steps of the first validation episode (with 4
    batches of 32, steps 0-127 of one episode: no carry, no placing). A fixed permutation spreads the
    batches kept over every validation episode and phase, and keeps them the same from epoch to epoch,
    so that epochs compare.
    """

    def __init__(self, dataset: Sized, num_replicas: int = 1, rank: int = 0):
        super().__init__(dataset, seed=0, epoch=0, num_replicas=num_replicas, rank=rank)

    def __iter__(self) -> Iterator[tuple[int, int]]:
        return iter(self.order(0))
