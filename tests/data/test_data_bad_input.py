"""Bad input (issue 3, item 8): each gives an error naming the file and the problem, before training."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

from maeselect.data import ChunkDataModule, DatasetError

T = 3


def prepare(data_dir, **kwargs) -> ChunkDataModule:
    args = dict(data_dir=str(data_dir), cameras=["top", "left"], chunk_size=T, image_size=16, batch_size=4,
                num_workers=0, val_fraction=0.0)
    args.update(kwargs)
    dm = ChunkDataModule(**args)
    dm.prepare_data()
    dm.setup("fit")
    return dm


def test_missing_dir_and_no_task(tmp_path):
    missing = tmp_path / "nowhere"
    with pytest.raises(DatasetError, match=r"nowhere does not exist and no task is configured") as e:
        prepare(missing)
    assert "insertion" in str(e.value), "the message lists the tasks that could generate it"
    with pytest.raises(DatasetError, match="does not exist"):
        ChunkDataModule(str(missing), ["top"]).setup("fit")  # setup without prepare_data too


def test_empty_dir_and_no_task(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(DatasetError, match=r"contains no \*\.hdf5 episode files"):
        prepare(tmp_path)


def bad_cases(episodes, d):
    """(file written, pattern the error must contain) for each kind of bad episode."""
    L = 10
    w = episodes.write_episode
    nan_action = np.stack([np.zeros(L), np.arange(L) + 0.5], 1).astype(np.float32)
    nan_action[4, 1] = np.nan
    inf_qpos = np.zeros((L, 3), np.float32)
    inf_qpos[7, 0] = np.inf
    return [
        (w(d / "no_qpos.hdf5", 1, L, drop=("observations/qpos",)), r"lacks dataset '/observations/qpos'"),
        (w(d / "no_action.hdf5", 1, L, drop=("action",)), r"lacks dataset '/action'.*expected ACT layout"),
        (w(d / "no_camera.hdf5", 1, L, cameras=("top", "front")),
         r"lacks camera\(s\) \['left'\].*has cameras \['front', 'top'\]"
         r".*configured with cameras \['top', 'left'\]"),
        (w(d / "mismatch.hdf5", 1, L, replace={"action": np.zeros((L - 1, 2), np.float32)}),
         r"lengths differ \(/observations/qpos 10, /action 9, /observations/images/top 10"),
        (w(d / "nan.hdf5", 1, L, replace={"action": nan_action}),
         r"'/action' holds NaN or inf at 1 step.*\[4\]"),
        (w(d / "inf.hdf5", 1, L, replace={"observations/qpos": inf_qpos}),
         r"'/observations/qpos' holds NaN or inf.*\[7\]"),
        (w(d / "short.hdf5", 1, 2 * T - 1), r"has 5 steps; expected at least 6"),
        (w(d / "float_images.hdf5", 1, L, replace={"observations/images/top": np.zeros((L, 16, 16, 3))}),
         r"'/observations/images/top' has shape \(10, 16, 16, 3\) and dtype float64; expected .* uint8"),
        (w(d / "dims.hdf5", 1, L, replace={"action": np.zeros((L, 5), np.float32)}),
         r"action_dim 5; expected 3 and 2 like 2 other episode\(s\) \(e.g. episode_ok.hdf5\)"),
    ]


def truncate(path, keep: float) -> None:
    size = os.path.getsize(path)
    with open(path, "r+b") as f:
        f.truncate(int(size * keep))


def test_each_bad_episode_is_named_with_its_problem(tmp_path, episodes):
    episodes.write_episode(tmp_path / "episode_ok.hdf5", 0, 10)
    episodes.write_episode(tmp_path / "episode_ok2.hdf5", 0, 11)  # two good ones outvote dims.hdf5
    cases = bad_cases(episodes, tmp_path)
    truncated = episodes.write_episode(tmp_path / "truncated.hdf5", 1, 10)
    truncate(truncated, 0.6)
    cases.append((truncated, r"truncated"))
    garbage = tmp_path / "garbage.hdf5"
    garbage.write_bytes(np.random.default_rng(0).bytes(4096))
    cases.append((garbage, r"cannot be opened as HDF5"))
    with pytest.raises(DatasetError) as e:
        prepare(tmp_path)
    message = str(e.value)
    assert f"{len(cases)} of {len(cases) + 2} episode(s)" in message and "skip_bad_episodes=True" in message
    lines = {line for line in message.splitlines() if line.startswith("  - ")}
    for path, pattern in cases:
        line = [x for x in lines if f"{path}:" in x]
        assert len(line) == 1, f"{path.name} not reported: {message}"
        assert re.search(pattern, line[0]), f"{path.name}: {line[0]!r} does not match {pattern!r}"
    assert not any("episode_ok" in x.split(":")[0] for x in lines)


@pytest.mark.parametrize("keep", [0.3, 0.9, 0.995])
def test_truncated_file_is_caught_at_any_cut(tmp_path, episodes, keep):
    path = episodes.write_episode(tmp_path / "episode_000000.hdf5", 0, 12)
    truncate(path, keep)
    with pytest.raises(DatasetError, match=re.escape(str(path))):
        prepare(tmp_path)


def test_skip_bad_episodes_warns_for_each(tmp_path, episodes):
    episodes.write_episode(tmp_path / "episode_ok.hdf5", 0, 10)
    episodes.write_episode(tmp_path / "episode_ok2.hdf5", 1, 12)
    cases = bad_cases(episodes, tmp_path)
    with pytest.warns(UserWarning) as record:
        dm = prepare(tmp_path, skip_bad_episodes=True)
    warned = [str(w.message) for w in record if "skipping bad episode" in str(w.message)]
    for path, _ in cases:
        assert sum(str(path) in w for w in warned) == 1
    assert [p.name for p in dm.episode_paths] == ["episode_ok.hdf5", "episode_ok2.hdf5"]
    assert {int(e) for b in dm.train_dataloader() for e in b["episode"]} == {0, 1}


def test_all_bad_with_skip_is_still_an_error(tmp_path, episodes):
    episodes.write_episode(tmp_path / "a.hdf5", 0, 10, drop=("action",))
    with pytest.warns(UserWarning, match="a.hdf5"), pytest.raises(DatasetError, match="no usable episode"):
        prepare(tmp_path, skip_bad_episodes=True)


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        (dict(cameras=[]), "non-empty list of camera names"),
        (dict(cameras=["top", "top"]), "twice"),
        (dict(cache="disk"), r"cache 'disk' is not one of \('auto', 'ram', 'none'\)"),
        (dict(crop_size=20), r"crop_size must be None or an integer in \[1, image_size=16\]"),
        (dict(val_fraction=1.0), r"val_fraction must be in \[0, 1\)"),
        (dict(chunk_size=0), "chunk_size must be an integer >= 1"),
    ],
)
def test_bad_options_are_named(tmp_path, kwargs, pattern):
    args = dict(data_dir=str(tmp_path), cameras=["top"], image_size=16)
    args.update(kwargs)
    with pytest.raises(ValueError, match=pattern):
        ChunkDataModule(**args)


def test_dataloader_before_setup_is_a_clear_error(tmp_path):
    with pytest.raises(RuntimeError, match="call setup"):
        ChunkDataModule(str(tmp_path), ["top"]).train_dataloader()


def test_frames_smaller_than_configured_are_refused(tmp_path, episodes):
    """A 240 px run must not silently upscale a 16 px collection sharing its data_dir."""
    import json

    episodes.write_dataset(tmp_path, [12, 12], size=16)
    (tmp_path / "meta.json").write_text(json.dumps({"task": None, "image_size": 16}))
    dm = ChunkDataModule(str(tmp_path), cameras=["top", "left"], chunk_size=4, image_size=32, num_workers=0)
    with pytest.raises(DatasetError, match="rendered at 16 px, smaller than data.image_size = 32"):
        dm.setup("fit")
    ok = ChunkDataModule(str(tmp_path), cameras=["top", "left"], chunk_size=4, image_size=8, num_workers=0)
    ok.setup("fit")  # downscaling is fine
