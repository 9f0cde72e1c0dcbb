"""Demonstration collection on the tiny MuJoCo task: layout, meta.json, determinism, resumption
after SIGKILL, refusal of mixed settings and clear errors. Real simulation, real HDF5 files."""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from tiny_task import TINY_EPISODES, TINY_SIZE  # tests/sim, put on sys.path by conftest.py

from maeselect.sim import episode_io
from maeselect.sim.base import TaskError
from maeselect.sim.collect import CollectError, collect, main

REPO = Path(__file__).resolve().parents[2]
TINY_PATH = str(Path(__file__).resolve().parent)
REFERENCE_SEEDS = [0, 1, 2, 4, 5, 6]  # seed 3 fails by design of the tiny expert


def digest(folder: Path) -> dict[str, str]:
    """sha256 of every visible file of a collection folder (hidden temp and lock files excluded)."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(folder).iterdir()) if not p.name.startswith(".")}


def hidden_temps(folder: Path) -> list[str]:
    return sorted(p.name for p in Path(folder).glob(f"{episode_io.TMP_PREFIX}*"))


def run_cli_subprocess(out: Path, *extra: str) -> subprocess.Popen:
    """``collect.main`` in a fresh interpreter with the tiny task registered (as a user's run)."""
    code = (f"import sys; sys.path.insert(0, {TINY_PATH!r})\n"
            "from maeselect.sim import registry\n"
            "registry.TASKS['tiny'] = 'tiny_task:TinyTask'\n"
            "from maeselect.sim.collect import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    args = ["--task", "tiny", "--episodes", str(TINY_EPISODES), "--out", str(out), "--image-size",
            str(TINY_SIZE), "--workers", "2", "--no-progress", *extra]
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for_episode(out: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not episode_io.episode_files(out):
        assert proc.poll() is None, f"collect exited early: {proc.communicate()}"
        assert time.monotonic() - t0 < timeout, "no episode written in time"
        time.sleep(0.01)


def spawned_workers(pid: int) -> list[int]:
    """Pids of the multiprocessing spawn workers among the children of ``pid``."""
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids += [int(k) for k in (task / "children").read_text().split()]
    workers = []
    for k in kids:
        try:
            cmd = Path(f"/proc/{k}/cmdline").read_bytes().decode(errors="replace")
        except FileNotFoundError:
            continue
        if "spawn_main" in cmd:
            workers.append(k)
    return workers


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


# ---------------------------------------------------------------------------------------------------

def test_episode_layout_and_contents(tiny_reference: Path, tiny: str) -> None:
    from tiny_task import TinyTask

    task = TinyTask()
    files = episode_io.episode_files(tiny_reference)
    assert sorted(files) == REFERENCE_SEEDS
    for seed, path in files.items():
        assert path.name == f"episode_{seed:06d}.hdf5"
        assert episode_io.verify_episode(path, task="tiny", cameras=["top", "side"], image_size=TINY_SIZE,
                                         state_dim=2, action_dim=2) == []
        with h5py.File(path, "r") as f:
            assert set(f.keys()) == {"observations", "action"}
            assert set(f["observations"].keys()) == {"qpos", "qvel", "images"}
            assert set(f["observations/images"].keys()) == {"top", "side"}
            for cam in ("top", "side"):
                ds = f[f"observations/images/{cam}"]
                assert ds.shape == (60, TINY_SIZE, TINY_SIZE, 3) and ds.dtype == np.uint8
                assert ds.chunks == (1, TINY_SIZE, TINY_SIZE, 3)
            for key in ("observations/qpos", "observations/qvel", "action"):
                assert f[key].shape == (60, 2) and f[key].dtype == np.float32
            assert f.attrs["sim"] == True  # noqa: E712  (numpy bool)
            assert f.attrs["task"] == "tiny" and int(f.attrs["seed"]) == seed and bool(f.attrs["success"])
    # Contents: action t is the expert's plan; the observation at t is the state *before* action t.
    seed = REFERENCE_SEEDS[1]
    ep = episode_io.read_episode(files[seed])
    plan = task.expert_actions(seed)
    np.testing.assert_array_equal(ep.action, plan.astype(np.float32))
    obs = task.reset(seed, ["top", "side"], TINY_SIZE)
    np.testing.assert_array_equal(ep.qpos[0], obs["qpos"].astype(np.float32))
    np.testing.assert_array_equal(ep.images["top"][0], obs["images"]["top"])
    for t in range(3):
        obs = task.step(plan[t], ["side"], TINY_SIZE).obs
    np.testing.assert_array_equal(ep.qpos[3], obs["qpos"].astype(np.float32))
    np.testing.assert_array_equal(ep.qvel[3], obs["qvel"].astype(np.float32))
    np.testing.assert_array_equal(ep.images["side"][3], obs["images"]["side"])
    assert ep.images["top"].std() > 0  # a real rendering, not a blank frame
    task.close()


def test_meta_json(tiny_reference: Path) -> None:
    meta = json.loads((tiny_reference / "meta.json").read_text())
    assert meta["task"] == "tiny" and meta["cameras"] == ["top", "side"] and meta["image_size"] == TINY_SIZE
    assert (meta["fps"], meta["episode_len"], meta["state_dim"], meta["action_dim"]) == (50, 60, 2, 2)
    assert meta["seeds"] == REFERENCE_SEEDS and meta["num_episodes"] == TINY_EPISODES
    assert [f["seed"] for f in meta["failures"]] == [3]
    assert "did not succeed" in meta["failures"][0]["reason"] and meta["failures"][0]["max_reward"] == 1
    assert meta["seeds_tried"] == 7 and meta["expert_success_rate"] == pytest.approx(6 / 7, abs=1e-4)
    assert meta["compression"] is None and meta["keep_failed"] is False and meta["complete"] is True
    assert hidden_temps(tiny_reference) == []


def test_workers_2_write_the_same_bytes_as_workers_1(tiny_reference: Path, tiny: str, tmp_path: Path):
    # Watch the folder while it fills: at every instant it must hold a prefix of the final seeds
    # (results are committed in seed order), which is what makes a killed run resumable exactly.
    seen: list[tuple[int, ...]] = []
    stop = threading.Event()

    def watch() -> None:
        while not stop.is_set():
            seen.append(tuple(episode_io.episode_files(tmp_path)))
            time.sleep(0.002)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        collect(tiny, tmp_path, TINY_EPISODES, image_size=TINY_SIZE, workers=2, progress=False)
    finally:
        stop.set()
        watcher.join()
    assert digest(tmp_path) == digest(tiny_reference)
    prefixes = {tuple(REFERENCE_SEEDS[:k]) for k in range(len(REFERENCE_SEEDS) + 1)}
    assert set(seen) <= prefixes and len(set(seen)) > 2


def test_keep_failed_and_compression(tiny_reference: Path, tiny: str, tmp_path: Path):
    meta = collect(tiny, tmp_path, 3, image_size=TINY_SIZE, seed=2, keep_failed=True, compression="lzf",
                   progress=False)
    files = episode_io.episode_files(tmp_path)
    assert sorted(files) == [2, 3, 4, 5] and meta["seeds"] == [2, 3, 4, 5]
    assert meta["failures"] == [{"seed": 3, "reason": meta["failures"][0]["reason"], "max_reward": 1.0,
                                 "kept": True}]
    failed = episode_io.read_episode(files[3])
    assert failed.attrs["success"] is False and len(failed) == 60
    with h5py.File(files[2], "r") as f:
        assert f["observations/images/top"].compression == "lzf"
    ours = episode_io.read_episode(files[4])
    ref = episode_io.read_episode(tiny_reference / "episode_000004.hdf5")
    for cam in ("top", "side"):
        np.testing.assert_array_equal(ours.images[cam], ref.images[cam])
    np.testing.assert_array_equal(ours.qpos, ref.qpos)


def test_resume_after_partial_run_and_stray_temp_files(tiny_reference: Path, tiny: str, tmp_path: Path):
    collect(tiny, tmp_path, 3, image_size=TINY_SIZE, progress=False)  # seeds 0, 1, 2
    before = {p.name: p.stat().st_ino for p in tmp_path.glob("episode_*.hdf5")}
    # What a killed run leaves: a half-written episode and meta.json under their temporary names.
    (tmp_path / f"{episode_io.TMP_PREFIX}episode_000004.hdf5.999999").write_bytes(b"\x89HDF half")
    (tmp_path / f"{episode_io.TMP_PREFIX}meta.json.999999").write_text("{")
    collect(tiny, tmp_path, TINY_EPISODES, image_size=TINY_SIZE, progress=False)
    assert digest(tmp_path) == digest(tiny_reference)
    assert hidden_temps(tmp_path) == []
    # The seeds already done were skipped, not rewritten.
    assert {n: (tmp_path / n).stat().st_ino for n in before} == before
    # A complete folder: nothing to do, nothing touched.
    stamp = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("episode_*.hdf5")}
    collect(tiny, tmp_path, TINY_EPISODES, image_size=TINY_SIZE, progress=False)
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("episode_*.hdf5")} == stamp


def test_corrupt_episode_is_moved_aside_and_recollected(tiny_reference: Path, tiny: str, tmp_path: Path):
    shutil.copytree(tiny_reference, tmp_path, dirs_exist_ok=True)
    bad = tmp_path / "episode_000002.hdf5"
    bad.write_bytes(bad.read_bytes()[:5000])  # truncated by hand: not something collect writes
    collect(tiny, tmp_path, TINY_EPISODES, image_size=TINY_SIZE, progress=False)
    assert (tmp_path / "episode_000002.hdf5.bad").exists()
    ref = digest(tiny_reference)
    got = digest(tmp_path)
    got.pop("episode_000002.hdf5.bad")
    assert got == ref


def test_sigkill_of_the_collector_then_rerun(tiny_reference: Path, tiny: str, tmp_path: Path):
    proc = run_cli_subprocess(tmp_path)
    wait_for_episode(tmp_path, proc)
    workers = spawned_workers(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    # Orphaned workers notice and leave instead of writing into the folder later.
    t0 = time.monotonic()
    while any(alive(w) for w in workers) and time.monotonic() - t0 < 10:
        time.sleep(0.05)
    assert workers and not any(alive(w) for w in workers)
    done = episode_io.episode_files(tmp_path)
    assert 0 < len(done) < TINY_EPISODES, "the run was not interrupted mid-way"
    assert set(done) <= set(REFERENCE_SEEDS)
    for path in done.values():  # no half-written episode under a final name
        assert episode_io.verify_episode(path, task="tiny", image_size=TINY_SIZE) == []
    collect(tiny, tmp_path, TINY_EPISODES, image_size=TINY_SIZE, workers=2, progress=False)
    assert digest(tmp_path) == digest(tiny_reference)
    assert hidden_temps(tmp_path) == []


def test_sigkill_of_a_worker_fails_cleanly_then_rerun(tiny_reference: Path, tiny: str, tmp_path: Path):
    proc = run_cli_subprocess(tmp_path)
    wait_for_episode(tmp_path, proc)
    workers = spawned_workers(proc.pid)
    assert workers
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "worker process died" in err and "rerun the same command" in err
    assert "Traceback" not in err
    collect(tiny, tmp_path, TINY_EPISODES, image_size=TINY_SIZE, progress=False)
    assert digest(tmp_path) == digest(tiny_reference)


def test_mismatched_settings_are_refused(tiny: str, tmp_path: Path) -> None:
    collect(tiny, tmp_path, 1, image_size=TINY_SIZE, progress=False)
    with pytest.raises(CollectError) as e:
        collect(tiny, tmp_path, 2, image_size=24, progress=False)
    assert "image_size=16" in str(e.value) and "image_size=24" in str(e.value)
    with pytest.raises(CollectError, match=r"cameras=\['top', 'side'\].*\n.*cameras=\['top', 'front'\]"):
        collect(tiny, tmp_path, 2, cameras=["top", "front"], image_size=TINY_SIZE, progress=False)
    with pytest.raises(CollectError, match="task='tiny'.*\n.*task='tiny_broken'"):
        collect("tiny_broken", tmp_path, 2, image_size=TINY_SIZE, progress=False)
    # Without meta.json the episode files themselves tell the settings.
    (tmp_path / "meta.json").unlink()
    with pytest.raises(CollectError, match="episode files.*image_size=16"):
        collect(tiny, tmp_path, 2, image_size=32, progress=False)
    assert sorted(episode_io.episode_files(tmp_path)) == [0]  # nothing was mixed in
    # The same settings in another camera order are the same dataset: extending is allowed.
    meta = collect(tiny, tmp_path, 2, cameras=["side", "top"], image_size=TINY_SIZE, progress=False)
    assert meta["seeds"] == [0, 1]


def test_unknown_task_and_camera_list_the_valid_ones(tiny: str, tmp_path: Path, capsys) -> None:
    with pytest.raises(TaskError, match=r"unknown task 'nope'.*'insertion'.*'tiny'"):
        collect("nope", tmp_path, 1, progress=False)
    with pytest.raises(TaskError, match=r"unknown camera\(s\) \['wrist'\].*\['front', 'side', 'top'\]"):
        collect(tiny, tmp_path, 1, cameras=["top", "wrist"], progress=False)
    assert not any(tmp_path.iterdir())  # refused before touching the folder
    assert main(["--task", "nope", "--episodes", "1", "--out", str(tmp_path)]) == 1
    assert main(["--task", "tiny", "--episodes", "1", "--out", str(tmp_path), "--cameras", "top,wrist"]) == 1
    err = capsys.readouterr().err
    assert "unknown task 'nope'" in err and "valid tasks" in err and "valid: ['front', 'side', 'top']" in err
    assert "Traceback" not in err


def test_unwritable_output_folder(tiny: str, tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(CollectError, match="not writable"):
        collect(tiny, blocker / "sub", 1, image_size=TINY_SIZE, progress=False)
    with pytest.raises(CollectError, match="not a folder"):
        collect(tiny, blocker, 1, image_size=TINY_SIZE, progress=False)
    if os.geteuid() != 0:  # root ignores permission bits
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        with pytest.raises(CollectError, match="not writable"):
            collect(tiny, ro, 1, image_size=TINY_SIZE, progress=False)
    assert main(["--task", "tiny", "--episodes", "1", "--out", str(blocker / "sub")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("collect: error: output folder") and "Traceback" not in err


def test_too_many_expert_failures_stop_with_a_clear_error(tiny: str, tmp_path: Path) -> None:
    with pytest.raises(CollectError, match=r"succeeded on only 0 of 6 seeds \(0..5\)"):
        collect("tiny_broken", tmp_path, 2, image_size=TINY_SIZE, progress=False)
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert [f["seed"] for f in meta["failures"]] == list(range(6)) and meta["seeds"] == []
    assert meta["complete"] is False and not episode_io.episode_files(tmp_path)


def test_a_second_collector_on_the_same_folder_is_refused(tiny: str, tmp_path: Path) -> None:
    with open(tmp_path / ".collect.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        with pytest.raises(CollectError, match="another collect"):
            collect(tiny, tmp_path, 1, image_size=TINY_SIZE, progress=False)


def test_cli_dispatch_and_progress(tiny: str, tmp_path: Path, capsys) -> None:
    sys.path.insert(0, str(REPO))
    import cli

    rc = cli.main(["collect", "--task", tiny, "--episodes", "2", "--out", str(tmp_path), "--image-size",
                   str(TINY_SIZE), "--cameras", "front"])
    assert rc == 0
    captured = capsys.readouterr()
    assert "2 episodes in" in captured.out and "expert success rate 100.0%" in captured.out
    assert "expert ok 2/2" in captured.err  # the progress bar's postfix
    ep = episode_io.read_episode(tmp_path / "episode_000000.hdf5")
    assert list(ep.images) == ["front"]
