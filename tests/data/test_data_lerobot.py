"""LeRobot v3.0 datasets in and out: the fixture LeRobot 0.4.4 itself wrote (bench/peers/lerobot/
write_fixture.py), our export in each codec read back, and the errors for damaged datasets."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("av")
pq = pytest.importorskip("pyarrow.parquet")

from maeselect.data import ChunkDataModule, DatasetError, EpisodeError  # noqa: E402
from maeselect.data.lerobot_export import export_lerobot  # noqa: E402
from maeselect.data.reader import detect_format, open_reader, scan_episodes  # noqa: E402
from maeselect.data.stats import compute_stats  # noqa: E402
from maeselect.data.video import probe  # noqa: E402

FIXTURE = Path(__file__).parent / "fixtures" / "lerobot_box_in_bin"
EPISODES_PARQUET = Path("meta/episodes/chunk-000/file-000.parquet")
DATA_PARQUET = Path("data/chunk-000/file-000.parquet")


@pytest.fixture
def fixture_copy(tmp_path) -> Path:
    """A writable copy (the data module writes stats.json into its data_dir)."""
    return Path(shutil.copytree(FIXTURE, tmp_path / "lerobot_box_in_bin"))


def test_fixture_written_by_lerobot_reads_as_lerobot_computed_it(fixture_copy):
    """States, actions, episode boundaries and decoded frames agree with the statistics LeRobot computed
    when it wrote the dataset (overall in meta/stats.json, per episode in meta/episodes)."""
    assert detect_format(fixture_copy) == "lerobot"
    reader = open_reader(fixture_copy)
    assert reader.cameras() == ["left", "top"] and reader.meta()["fps"] == 50
    infos = scan_episodes(reader, ["left", "top"], min_length=2)
    assert [i.name for i in infos] == ["episode_000000", "episode_000001", "episode_000002"]
    stats = json.loads((fixture_copy / "meta" / "stats.json").read_text())
    state = np.concatenate([i.qpos for i in infos])
    for stat in ("mean", "min", "max", "std"):
        np.testing.assert_allclose(getattr(state, stat)(axis=0), stats["observation.state"][stat], atol=1e-5)
        np.testing.assert_allclose(
            getattr(np.concatenate([i.action for i in infos]), stat)(axis=0), stats["action"][stat], atol=1e-5
        )
    per_episode = pq.read_table(fixture_copy / EPISODES_PARQUET).to_pylist()
    for info, row in zip(infos, per_episode, strict=True):
        assert info.length == row["length"]
        np.testing.assert_allclose(info.qpos.mean(axis=0), row["stats/observation.state/mean"], atol=1e-5)
    for cam in ("left", "top"):
        frames = np.concatenate([reader.frames(i, cam, 0, i.length) for i in infos]).astype(np.float64) / 255
        # LeRobot's image statistics come from the frames before encoding: AV1 shifts means by < 0.01.
        np.testing.assert_allclose(
            frames.reshape(-1, 3).mean(axis=0),
            np.ravel(stats[f"observation.images.{cam}"]["mean"]),
            atol=0.01,
        )
    # Random access (cache: none) returns the same frames as decoding the whole episode.
    whole = reader.frames(infos[1], "top", 0, infos[1].length)
    np.testing.assert_array_equal(reader.frames(infos[1], "top", 137, 141), whole[137:141])


def test_datamodule_on_lerobot_data_infers_cameras_and_keeps_pairs_inside_episodes(fixture_copy, caplog):
    import logging

    dm = ChunkDataModule(str(fixture_copy), cameras=None, chunk_size=20, image_size=32, batch_size=8,
                         num_workers=0, val_fraction=0.34, cache="ram")
    assert dm.inferred() == {"format": "lerobot", "cameras": ["left", "top"], "state_dim": 7, "action_dim": 7,
                             "episodes": 3, "fps": 50}
    with caplog.at_level(logging.INFO, logger="maeselect.data.datamodule"):
        dm.prepare_data()
        dm.setup("fit")
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("inferred from")]
    assert lines == [f"inferred from {fixture_copy}: format lerobot, cameras ['left', 'top'], state_dim 7, "
                     "action_dim 7, episodes 3"]
    infos = dm.episode_infos
    train = [infos[i] for i in dm.train_ids]
    expected = compute_stats([i.qpos for i in train], [i.action for i in train])
    np.testing.assert_allclose(dm.stats["qpos"]["mean"], expected["qpos"]["mean"])
    assert dm.spec["fps"] == 50 and dm.spec["state_dim"] == 7
    batch = next(iter(dm.train_dataloader()))
    assert batch["images"].shape == (8, 2, 3, 32, 32)
    for e, t in zip(batch["episode"].tolist(), batch["t"].tolist(), strict=True):
        info = infos[e]
        assert t + 20 <= info.length - 1  # the second chunk starts inside the same episode
    np.testing.assert_array_equal(batch["qpos"][0].numpy(), infos[batch["episode"][0]].qpos[batch["t"][0]])
    # The RAM cache and per-sample decoding (cache: none) give the same images.
    dm2 = ChunkDataModule(str(fixture_copy), cameras=["top"], chunk_size=20, image_size=32, num_workers=0,
                          val_fraction=0.34, cache="none")
    dm2.setup("fit")
    sample = dm2.train_set[5]
    pos, t = dm.train_set.index[5]
    np.testing.assert_array_equal(sample["images"][0].numpy(), dm.train_set.images[dm.train_ids[pos]][t, 1])


def smooth_frames(length: int, k: int, h: int, w: int) -> np.ndarray:
    """Frames a video codec keeps well (smooth gradients) that still change visibly every step."""
    yy, xx = np.mgrid[0:h, 0:w]
    t = np.arange(length)[:, None, None]
    frames = np.stack([np.broadcast_to(40 + 3 * t + 2 * xx + 60 * k, (length, h, w)),
                       np.broadcast_to(60 + 4 * yy + 0 * t, (length, h, w)),
                       np.broadcast_to(200 - 2 * t + 0 * xx, (length, h, w))], axis=-1)
    return np.clip(frames, 0, 255).astype(np.uint8)


@pytest.fixture
def hdf5_demos(tmp_path, episodes) -> Path:
    data = tmp_path / "demos"
    data.mkdir()
    for ep, length in enumerate([30, 24]):
        episodes.write_episode(
            data / f"episode_{ep:06d}.hdf5", ep, length, size=32,
            replace={f"observations/images/{c}": smooth_frames(length, k, 32, 32)
                     for k, c in enumerate(("top", "left"))},
        )
    (data / "meta.json").write_text(json.dumps({"fps": 20, "task": "box_in_bin"}))
    return data


@pytest.mark.parametrize("codec,decoder", [("av1", "libdav1d"), ("h264", "h264"), ("mpeg4", "mpeg4")])
def test_export_then_read_back_in_every_codec(hdf5_demos, tmp_path, codec, decoder):
    out = export_lerobot(hdf5_demos, tmp_path / f"export_{codec}", codec=codec, progress=False)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 20 and info["total_frames"] == 54
    assert info["features"]["observation.images.top"]["info"]["video.codec"] == codec
    assert probe(out / "videos/observation.images.top/chunk-000/file-000.mp4")["codec"] == decoder
    src = scan_episodes(open_reader(hdf5_demos), ["top", "left"], 1)
    back = scan_episodes(open_reader(out), ["top", "left"], 1)
    reader = open_reader(out)
    assert [b.length for b in back] == [30, 24]
    for s, b in zip(src, back, strict=True):
        np.testing.assert_array_equal(b.qpos, s.qpos)
        np.testing.assert_array_equal(b.action, s.action)
        for k, cam in enumerate(("top", "left")):
            got = reader.frames(b, cam, 0, b.length).astype(np.int16)
            ref = smooth_frames(s.length, k, 32, 32).astype(np.int16)
            err = np.abs(got - ref).mean(axis=(1, 2, 3))
            assert err.max() < 4.0, (codec, cam, err.max())
            # Aligned: each frame is nearer its own source frame than the next one (3-4 levels apart).
            assert (err[:-1] < np.abs(got[:-1] - ref[1:]).mean(axis=(1, 2, 3))).all()


def test_export_cli_is_atomic_and_never_overwrites(hdf5_demos, tmp_path, episodes, capsys):
    import cli

    out = tmp_path / "exported"
    assert cli.main(["export", "--format", "lerobot", "--data", str(hdf5_demos), "--out", str(out),
                     "--codec", "h264", "--no-progress"]) == 0
    assert (out / "meta" / "info.json").is_file()
    assert cli.main(["export", "--format", "lerobot", "--data", str(hdf5_demos), "--out", str(out)]) == 1
    assert "exists" in capsys.readouterr().err
    # A failure half-way (the second episode's frames have another size) leaves no folder behind.
    episodes.write_episode(hdf5_demos / "episode_000002.hdf5", 2, 20, size=16)
    bad = tmp_path / "bad"
    with pytest.raises(EpisodeError, match="episode_000002.hdf5.*one size"):
        export_lerobot(hdf5_demos, bad, codec="h264", progress=False)
    assert not bad.exists() and not list(tmp_path.glob(".bad.*"))


def _truncate(path: Path, keep: float) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def test_damaged_lerobot_datasets_fail_naming_the_file(fixture_copy):
    def scan(cameras=("left", "top")):
        return scan_episodes(open_reader(fixture_copy), list(cameras), 2)

    no_camera = r"info.json: has no camera\(s\) \['wrist'\].*cameras are \['left', "
    with pytest.raises(EpisodeError, match=no_camera):
        open_reader(fixture_copy).read_episode("episode_000000", ["wrist"], 2)
    disagree = r"(?s)1 of 3 episode.*episode_000001 has 300 rows but .*length 299"
    with pytest.raises(DatasetError, match=disagree):
        table = pq.read_table(fixture_copy / EPISODES_PARQUET)
        lengths = table.column("length").to_pylist()
        lengths[1] = 299
        pq.write_table(table.set_column(table.column_names.index("length"), "length", [lengths]),
                       fixture_copy / EPISODES_PARQUET)
        scan()
    shutil.copy(FIXTURE / EPISODES_PARQUET, fixture_copy / EPISODES_PARQUET)
    video = fixture_copy / "videos/observation.images.top/chunk-000/file-000.mp4"
    _truncate(video, 0.6)
    with pytest.raises((DatasetError, EpisodeError), match=r"observation.images.top/chunk-000/file-000.mp4"):
        reader = open_reader(fixture_copy)
        infos = scan_episodes(reader, ["left", "top"], 2)  # the index may survive: decoding then fails
        for info in infos:
            reader.frames(info, "top", 0, info.length)
        raise AssertionError("a truncated mp4 decoded completely")
    shutil.copy(FIXTURE / video.relative_to(fixture_copy), video)
    _truncate(fixture_copy / DATA_PARQUET, 0.5)
    with pytest.raises(DatasetError, match=r"(?s)data/chunk-000/file-000.parquet: unreadable parquet"):
        scan()
    shutil.copy(FIXTURE / DATA_PARQUET, fixture_copy / DATA_PARQUET)
    info = json.loads((fixture_copy / "meta" / "info.json").read_text())
    info["codebase_version"] = "v2.1"
    (fixture_copy / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"(?s)info.json: codebase_version 'v2.1'.*'v3.0' only.*convert"):
        scan()
    with pytest.raises(ValueError, match=r"data.format 'zarr' is not one of \['auto', 'act_hdf5', 'lero"):
        ChunkDataModule(str(fixture_copy), format="zarr")
