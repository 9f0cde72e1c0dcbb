"""Statistics over training episodes, stats.json, normalisation from checkpoints; resizing; spec."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest
import torch

from maeselect.data import ChunkDataModule
from maeselect.data.transforms import fit_frames
from maeselect.normalize import Normalizer

LENGTHS = [9, 12, 8, 10, 11, 13]


def make_dm(data_dir, **kwargs) -> ChunkDataModule:
    args = dict(data_dir=str(data_dir), cameras=["top", "left"], chunk_size=4, image_size=16, batch_size=8,
                num_workers=0, val_fraction=0.34, split_seed=0)
    args.update(kwargs)
    dm = ChunkDataModule(**args)
    dm.prepare_data()
    dm.setup("fit")
    return dm


def numpy_stats(data_dir, ids):
    files = sorted(data_dir.glob("*.hdf5"))
    out = {}
    for key, name in (("qpos", "observations/qpos"), ("action", "action")):
        x = np.concatenate([h5py.File(files[i], "r")[name][()] for i in ids]).astype(np.float64)
        out[key] = {"mean": x.mean(0), "std": x.std(0), "min": x.min(0), "max": x.max(0)}
    return out


def test_stats_are_over_training_episodes_and_round_trip(tmp_path, episodes):
    episodes.write_dataset(tmp_path, LENGTHS)
    dm = make_dm(tmp_path)
    expect = numpy_stats(tmp_path, dm.train_ids)
    everything = numpy_stats(tmp_path, range(len(LENGTHS)))
    for key in ("qpos", "action"):
        for k in ("mean", "std", "min", "max"):
            np.testing.assert_allclose(dm.stats[key][k], expect[key][k], rtol=1e-6)
    # Validation episodes are left out: the statistics differ from those of all episodes.
    assert not np.allclose(dm.stats["qpos"]["mean"], everything["qpos"]["mean"])
    assert dm.stats["count"] == sum(LENGTHS[i] for i in dm.train_ids)

    saved = json.loads((tmp_path / "stats.json").read_text())
    assert saved["qpos"] == dm.stats["qpos"] and saved["action"] == dm.stats["action"]
    assert not list(tmp_path.glob(".stats.json.*")), "no temporary file left behind"

    # Same split and cameras: the file is read, not recomputed (a marked value survives).
    saved["qpos"]["mean"][0] = 12345.0
    (tmp_path / "stats.json").write_text(json.dumps(saved))
    assert make_dm(tmp_path).stats["qpos"]["mean"][0] == 12345.0
    # Another split or camera set: recomputed from the files.
    other = make_dm(tmp_path, split_seed=5)
    assert other.train_ids != dm.train_ids
    expect_other = numpy_stats(tmp_path, other.train_ids)["qpos"]["mean"]
    np.testing.assert_allclose(other.stats["qpos"]["mean"], expect_other)
    assert make_dm(tmp_path, cameras=["top"]).stats["qpos"]["mean"][0] != 12345.0
    # A regenerated episode (new mtime) invalidates the file too.
    make_dm(tmp_path)
    episodes.write_episode(sorted(tmp_path.glob("*.hdf5"))[dm.train_ids[0]], 99, 12)
    assert make_dm(tmp_path).stats["qpos"]["max"][0] == 99


class Head(torch.nn.Module):
    """Stands in for a model: it owns the normaliser, as every maeselect model does."""

    def __init__(self, stats=None, mode="minmax"):
        super().__init__()
        self.normalizer = Normalizer(stats, mode=mode, dims={"qpos": 3, "action": 2})
        self.linear = torch.nn.Linear(2, 2)


@pytest.mark.parametrize("mode", ["minmax", "meanstd"])
def test_checkpoint_reproduces_normalisation_without_the_dataset(tmp_path, episodes, mode):
    data = episodes.write_dataset(tmp_path / "data", LENGTHS)
    dm = make_dm(data)
    batch = next(iter(dm.train_dataloader()))
    s = dm.stats
    if mode == "minmax":
        lo, hi = np.array(s["action"]["min"]), np.array(s["action"]["max"])
        expect = (batch["actions"].numpy() - (hi + lo) / 2) / ((hi - lo) / 2)
        assert expect.min() >= -1 - 1e-6 and expect.max() <= 1 + 1e-6
    else:
        expect = (batch["actions"].numpy() - np.array(s["action"]["mean"])) / np.array(s["action"]["std"])
    head = Head(dm.stats, mode)
    got = head.normalizer.normalize("action", batch["actions"])
    np.testing.assert_allclose(got.numpy(), expect, rtol=1e-5, atol=1e-6)
    # qpos dimension 0 (the episode number) is constant in no split, but guard the arithmetic anyway.
    q = head.normalizer.normalize("qpos", batch["qpos"])
    assert torch.isfinite(q).all()

    torch.save(head.state_dict(), tmp_path / "head.ckpt")
    shutil.rmtree(data)  # inference must not need the dataset
    restored = Head(None, mode)
    restored.load_state_dict(torch.load(tmp_path / "head.ckpt"))
    assert torch.equal(restored.normalizer.normalize("action", batch["actions"]), got)
    assert torch.allclose(restored.normalizer.unnormalize("action", got), batch["actions"], atol=1e-5)


def rig_frames(length: int) -> np.ndarray:
    """480x640 frames: a dark 480x480 centre and bright 80-pixel side bands."""
    frames = np.zeros((length, 480, 640, 3), np.uint8)
    frames[:, :, :80] = 255
    frames[:, :, -80:] = 255
    frames[:, 200:280, 280:360, 1] = 200  # a green square at the centre
    return frames


@pytest.mark.parametrize("square_crop", [True, False])
def test_rig_frames_are_fitted_to_image_size(tmp_path, episodes, square_crop):
    frames = rig_frames(6)
    episodes.write_episode(tmp_path / "episode_000000.hdf5", 0, 6, cameras=("cam_high",),
                           replace={"observations/images/cam_high": frames})
    got = {}
    for cache in ("ram", "none"):
        dm = make_dm(tmp_path, cameras=["cam_high"], chunk_size=2, image_size=24, val_fraction=0,
                     square_crop=square_crop, cache=cache)
        images = next(iter(dm.train_dataloader()))["images"]
        assert images.shape[1:] == (1, 3, 24, 24) and images.dtype == torch.uint8
        got[cache] = images
    assert torch.equal(got["ram"], got["none"]), "cache and on-the-fly fitting must agree"
    img = got["ram"][0, 0].float()
    if square_crop:
        assert img[:, :, :2].max() < 5, "the side bands are cropped away"
    else:
        assert img[:, :, 0].min() > 250 and img[:, :, -1].min() > 250, "the side bands are squeezed in"
        # Squeezing 640 -> 24 makes each band 80 / 640 * 24 = 3 pixels wide.
        assert img[0, 12, :2].min() > 250 and img[0, 12, 5:19].max() < 5
    assert img[1, 12, 12] > 150, "the centre square survives"


def test_fit_frames_keeps_matching_frames_and_resizes_others():
    frames = np.random.default_rng(0).integers(0, 256, (3, 16, 16, 3), dtype=np.uint8)
    np.testing.assert_array_equal(fit_frames(frames, 16), frames.transpose(0, 3, 1, 2))
    flat = np.full((2, 30, 40, 3), 77, np.uint8)
    for square in (True, False):
        out = fit_frames(flat, 8, square_crop=square)
        assert out.shape == (2, 3, 8, 8) and (out == 77).all()


def test_spec_comes_from_files_and_meta(tmp_path, episodes):
    episodes.write_dataset(tmp_path, [10, 10, 10])
    dm = make_dm(tmp_path, crop_size=12)
    assert dm.spec == {"task": None, "cameras": ["top", "left"], "chunk_size": 4, "image_size": 16,
                       "crop_size": 12, "state_dim": 3, "action_dim": 2, "fps": 50}
    (tmp_path / "meta.json").write_text(json.dumps({"task": "insertion", "fps": 25}))
    dm = make_dm(tmp_path, task="insertion")
    assert dm.spec["task"] == "insertion" and dm.spec["fps"] == 25 and dm.spec["crop_size"] == 16
    from maeselect.data import DatasetError

    mismatch = r"meta.json says .* task 'insertion'.* configured with task 'box_in_bin'"
    with pytest.raises(DatasetError, match=mismatch):
        make_dm(tmp_path, task="box_in_bin")


def test_cache_auto_respects_the_budget(tmp_path, episodes):
    episodes.write_dataset(tmp_path, [10, 10])
    assert make_dm(tmp_path, cache="auto").cache_mode == "ram"
    # 2 episodes x 10 steps x 2 views x 3 x 16 x 16 = 30720 bytes > 1e-6 GB.
    small = make_dm(tmp_path, cache="auto", ram_budget_gb=1e-6)
    assert small.cache_mode == "none" and small._images == {}
