"""Property-based tests (hypothesis) of the training sampler behind resumption and DDP sharding
(maeselect/data/sampler.py): for any dataset length, world size, seed and epoch the ranks' shards
partition the epoch's permutation, each sample's augmentation seed is the same on every rank, and
the order is a function of (seed, epoch) only.

The HDF5 reader and the batch contract are property-tested in tests/data/test_data_properties.py
(random shapes, dtypes, missing keys and lengths -> a correct batch or a DatasetError naming the file).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from maeselect.data.sampler import EpochShuffleSampler


@settings(max_examples=200, deadline=None)
@given(n=st.integers(0, 60), world=st.integers(1, 5), seed=st.integers(0, 2**31 - 1),
       epoch=st.integers(0, 10**4))
def test_shards_partition_the_permutation(n, world, seed, epoch):
    shards = [EpochShuffleSampler(range(n), seed, epoch, world, r) for r in range(world)]
    orders = [list(s) for s in shards]
    size = math.ceil(n / world)
    assert all(len(o) == size == len(s) for o, s in zip(orders, shards, strict=True))
    indices = [i for o in orders for i, _ in o]
    assert set(indices) == set(range(n))  # every sample, padded to equal shards by repeating evenly
    if n:
        counts = np.bincount(indices, minlength=n)
        assert counts.min() >= (size * world) // n and counts.max() <= math.ceil(size * world / n)
    # One augmentation seed per sample and epoch, whichever rank draws it.
    seeds: dict[int, int] = {}
    for i, s in (pair for o in orders for pair in o):
        assert seeds.setdefault(i, s) == s
    assert all(s.epoch == epoch + 1 for s in shards)  # a pass counts itself
    again = EpochShuffleSampler(range(n), seed, epoch, world, 0)
    assert list(again) == orders[0]  # a function of (seed, epoch): what a resumed run relies on


@settings(max_examples=50, deadline=None)
@given(n=st.integers(8, 60), seed=st.integers(0, 2**31 - 1))
def test_passes_differ_and_ignore_set_epoch(n, seed):
    s = EpochShuffleSampler(range(n), seed)
    first = list(s)
    s.set_epoch(0)  # Lightning calls it, at times too late on resume: the sampler counts passes itself
    second = list(s)
    assert [i for i, _ in first] != [i for i, _ in second]
    assert first == list(EpochShuffleSampler(range(n), seed, 0)) and second == list(
        EpochShuffleSampler(range(n), seed, 1))


def test_a_sample_seed_fixes_its_crop(tmp_path):
    """The dataset draws the random crop of ``(index, seed)`` from the seed: repeatable, and varied."""
    import h5py

    from maeselect.data import ChunkDataModule

    rng = np.random.default_rng(0)
    with h5py.File(tmp_path / "episode_000000.hdf5", "w") as f:
        f["observations/qpos"] = rng.normal(size=(12, 2)).astype(np.float32)
        f["action"] = rng.normal(size=(12, 2)).astype(np.float32)
        f["observations/images/top"] = rng.integers(0, 256, (12, 16, 16, 3), dtype=np.uint8)
    dm = ChunkDataModule(str(tmp_path), ["top"], chunk_size=3, image_size=16, crop_size=9, num_workers=0,
                         val_fraction=0.0)
    dm.prepare_data()
    dm.setup("fit")
    ds = dm.train_set
    assert torch.equal(ds[(4, 123)]["images"], ds[(4, 123)]["images"])
    crops = {ds[(4, s)]["images"].numpy().tobytes() for s in range(20)}
    assert len(crops) > 5
    assert torch.equal(ds[(4, 5)]["next_images"], ds[(4, 5)]["next_images"])
