"""Sampling: every pair is consecutive, from one episode, padded like ACT; split; crops; workers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from maeselect.contract import ChunkBatch, center_crop
from maeselect.data import ChunkDataModule, split_episodes

T = 4
LENGTHS = [9, 12, 8, 10, 11]


def make_dm(data_dir, **kwargs) -> ChunkDataModule:
    args = dict(data_dir=str(data_dir), cameras=["top", "left"], chunk_size=T, image_size=16, batch_size=7,
                num_workers=0, val_fraction=0.4, split_seed=0)
    args.update(kwargs)
    dm = ChunkDataModule(**args)
    dm.prepare_data()
    dm.setup("fit")
    return dm


def batches(dm: ChunkDataModule, split: str = "both") -> list[ChunkBatch]:
    out = list(dm.train_dataloader()) if split in ("both", "train") else []
    if split in ("both", "val") and dm.val_set is not None:
        out += list(dm.val_dataloader())
    return out


def samples(batch_list: list[ChunkBatch]):
    """Unbatch into per-sample dicts."""
    for b in batch_list:
        for i in range(len(b["t"])):
            yield {k: v[i] for k, v in b.items()}


def check_chunk(s, prefix: str, ep: int, start: int, length: int, camera_numbers: list[int]) -> None:
    """The chunk at ``start`` of episode ``ep`` as encoded by conftest."""
    assert s[f"{prefix}qpos"].tolist() == pytest.approx([ep, start, 100 * ep + start**1.5], rel=1e-6)
    steps = np.arange(start, start + T)
    pad = steps >= length
    assert s[f"{prefix}is_pad"].tolist() == pad.tolist()
    expect = np.stack([np.full(T, ep), np.minimum(steps, length - 1) + 0.5], axis=1)
    np.testing.assert_array_equal(s[f"{prefix}actions"].numpy(), expect)
    images = s[f"{prefix}images"]
    for v, k in enumerate(camera_numbers):
        assert (images[v, 0] == (start + 50 * k) % 256).all()


@pytest.mark.parametrize("cache", ["none", "ram"])
def test_every_pair_is_consecutive_and_padded(tmp_path, episodes, cache):
    episodes.write_dataset(tmp_path, LENGTHS)
    dm = make_dm(tmp_path, cache=cache)
    assert dm.cache_mode == cache
    seen = set()
    for b in batches(dm):
        assert set(b) == set(ChunkBatch.__annotations__)
        assert b["images"].dtype == torch.uint8 and b["images"].shape[1:] == (2, 3, 16, 16)
        assert b["qpos"].dtype == torch.float32 and b["actions"].dtype == torch.float32
        assert b["actions"].shape[1:] == (T, 2) and b["is_pad"].dtype == torch.bool
    for s in samples(batches(dm)):
        e, t = int(s["episode"]), int(s["t"])
        ep = int(dm.episode_paths[e].stem.split("_")[1])
        length = LENGTHS[ep]
        assert 0 <= t <= length - T - 1
        check_chunk(s, "", ep, t, length, [0, 1])
        check_chunk(s, "next_", ep, t + T, length, [0, 1])  # next chunk starts exactly T later
        seen.add((e, t))
    assert seen == {(e, t) for e, n in enumerate(LENGTHS) for t in range(n - T)}
    # The last pair of an episode pads all but the first row of the second chunk.
    assert sum(1 for _ in samples(batches(dm))) == sum(n - T for n in LENGTHS)


def test_single_chunks_cover_every_step(tmp_path, episodes):
    episodes.write_dataset(tmp_path, LENGTHS)
    dm = make_dm(tmp_path, pairs=False, val_fraction=0.0)
    assert dm.val_dataloader() == []
    seen = set()
    for s in samples(batches(dm)):
        assert not any(k.startswith("next_") for k in s)
        e, t = int(s["episode"]), int(s["t"])
        check_chunk(s, "", e, t, LENGTHS[e], [0, 1])
        seen.add((e, t))
    assert seen == {(e, t) for e, n in enumerate(LENGTHS) for t in range(n)}


def test_view_order_follows_cameras(tmp_path, episodes):
    episodes.write_dataset(tmp_path, [8, 8], cameras=("top", "left", "front"))
    dm = make_dm(tmp_path, cameras=["front", "top"], val_fraction=0.0)
    for s in samples(batches(dm)):
        check_chunk(s, "", int(s["episode"]), int(s["t"]), 8, [2, 0])


def test_split_is_by_episode_deterministic_and_disjoint(tmp_path, episodes):
    for n in (2, 3, 10, 21):
        for frac in (0.1, 0.25, 0.5):
            train, val = split_episodes(n, frac, seed=3)
            assert (train, val) == split_episodes(n, frac, seed=3)
            assert not set(train) & set(val) and sorted(train + val) == list(range(n))
            assert len(val) == min(n - 1, max(1, round(frac * n)))
    assert split_episodes(10, 0.3, 0) != split_episodes(10, 0.3, 1)
    assert split_episodes(1, 0.5, 0) == ([0], [])
    assert split_episodes(5, 0.0, 0) == (list(range(5)), [])

    episodes.write_dataset(tmp_path, LENGTHS)
    dm = make_dm(tmp_path, split_seed=7)
    train_eps = {int(e) for b in dm.train_dataloader() for e in b["episode"]}
    val_eps = {int(e) for b in dm.val_dataloader() for e in b["episode"]}
    assert train_eps == set(dm.train_ids) and val_eps == set(dm.val_ids) and not train_eps & val_eps
    assert (dm.train_ids, dm.val_ids) == split_episodes(len(LENGTHS), 0.4, 7)


def test_one_episode_has_no_validation_split(tmp_path, episodes):
    episodes.write_dataset(tmp_path, [10])
    with pytest.warns(UserWarning, match="no validation split"):
        dm = make_dm(tmp_path)
    assert dm.val_dataloader() == [] and len(dm.train_set) == 10 - T


def crop_offsets_of(images: torch.Tensor) -> tuple[int, int]:
    """(top, left) of a crop of encoded frames (channel 1 = row, channel 2 = column)."""
    return int(images[..., 1, 0, 0].flatten()[0]), int(images[..., 2, 0, 0].flatten()[0])


def test_random_crop_is_shared_by_views_and_chunks(tmp_path, episodes):
    episodes.write_dataset(tmp_path, [20, 20, 20])
    dm = make_dm(tmp_path, crop_size=11, val_fraction=0.34)
    offsets = set()
    for s in samples(batches(dm, "train")):
        assert s["images"].shape == (2, 3, 11, 11)
        both = torch.stack([s["images"], s["next_images"]])  # (2 chunks, V, 3, 11, 11)
        top, left = crop_offsets_of(both)
        # Every view of both chunks has the same window (rows top.., columns left..).
        assert (both[..., 1, :, :] == (top + torch.arange(11)).view(11, 1)).all()
        assert (both[..., 2, :, :] == (left + torch.arange(11)).view(1, 11)).all()
        offsets.add((top, left))
    assert len(offsets) > 3, "training crops should be random"
    full = torch.from_numpy(episodes.encoded_frames(1, 0, 16, 16)[0]).permute(2, 0, 1)
    for s in samples(batches(dm, "val")):
        assert crop_offsets_of(s["images"]) == (2, 2) == crop_offsets_of(s["next_images"])
        assert (s["images"][0, 1:] == center_crop(full, 11)[1:]).all()


def test_random_crop_off_uses_centre_crop_in_training(tmp_path, episodes):
    episodes.write_dataset(tmp_path, [10, 10])
    dm = make_dm(tmp_path, crop_size=12, random_crop=False)
    assert {crop_offsets_of(s["images"]) for s in samples(batches(dm))} == {(2, 2)}


def test_workers_give_the_same_samples(tmp_path, episodes):
    episodes.write_dataset(tmp_path, [12, 10, 9])
    by_workers = {}
    for workers in (0, 2):
        dm = make_dm(tmp_path, num_workers=workers, val_fraction=0.0, cache="none", batch_size=8)
        torch.manual_seed(0)
        loader = dm.train_dataloader()
        assert loader.persistent_workers == (workers > 0)
        got = {}
        for s in samples(list(loader)):
            got[(int(s["episode"]), int(s["t"]))] = (s["images"], s["next_actions"])
        by_workers[workers] = got
        dm.teardown()
    assert by_workers[0].keys() == by_workers[2].keys()
    assert len(by_workers[0]) == (12 - T) + (10 - T) + (9 - T)
    for key, (images, actions) in by_workers[0].items():
        assert torch.equal(images, by_workers[2][key][0]) and torch.equal(actions, by_workers[2][key][1])


def test_a_cut_short_validation_spans_every_val_episode_the_same_way_each_epoch(tmp_path, episodes):
    """``limit_val_batches`` keeps the first batches: they must come from every validation episode and
    phase, not from the start of the first one, and be the same samples every epoch."""
    lengths = [40, 44, 38, 42, 41]
    episodes.write_dataset(tmp_path, lengths)
    dm = make_dm(tmp_path, val_fraction=0.4, batch_size=6)
    first = next(iter(dm.val_dataloader()))
    assert {int(e) for e in first["episode"]} == set(dm.val_ids)  # 6 of ~70 samples, both episodes
    assert int(first["t"].max()) > 20  # not only the first steps
    again = next(iter(dm.val_dataloader()))
    for key in ("episode", "t"):
        assert first[key].tolist() == again[key].tolist()
    every = [(int(e), int(t)) for b in dm.val_dataloader() for e, t in zip(b["episode"], b["t"], strict=True)]
    assert len(every) == len(set(every)) == len(dm.val_set)  # a whole pass still sees each sample once
