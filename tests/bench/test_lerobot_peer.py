"""Our export loads in the real LeRobot (0.4.4, in its own venv built by `make peers`), and LeRobot's
own writer's output reads in maeselect. Slow: it needs the peer venv (about 6 GB) and runs the sim."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PEER = ROOT / "bench" / "peers" / "lerobot"
PEER_PY = PEER / ".venv" / "bin" / "python"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    if not PEER_PY.exists():
        pytest.skip(f"the LeRobot peer venv {PEER_PY} is not built: run `make peers`")
    from maeselect.sim.collect import collect

    out = tmp_path_factory.mktemp("box_in_bin")
    collect("box_in_bin", out, episodes=2, cameras=["top", "left"], image_size=32, seed=0, workers=1,
            progress=False)
    return out


def _peer(*args: str) -> subprocess.CompletedProcess:
    # From the repository root: `-m bench` finds the package there (the peer venv does not install it).
    return subprocess.run([str(PEER_PY), *args], capture_output=True, text=True, timeout=900, cwd=ROOT,
                          env={"PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"})


@pytest.mark.parametrize("codec", ["av1", "h264"])
def test_lerobot_loads_our_export_and_matches_the_hdf5(demos, tmp_path, codec):
    from maeselect.data.lerobot_export import export_lerobot

    out = export_lerobot(demos, tmp_path / "export", codec=codec, progress=False)
    report = tmp_path / "check.json"
    run = _peer("-m", "bench", "lerobot_check_export", "--export", str(out), "--hdf5", str(demos),
                "--json", str(report))
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = json.loads(report.read_text())
    assert summary["ok"] and summary["episodes"] == 2 and summary["frames"] == 600
    assert summary["state_max_abs_diff"] == 0 and summary["action_max_abs_diff"] == 0
    assert max(summary["mean_abs_error"].values()) < 8


def test_lerobots_own_writer_output_reads_in_maeselect(demos, tmp_path):
    from maeselect.data.reader import open_reader, scan_episodes
    from maeselect.sim import episode_io

    out = tmp_path / "written_by_lerobot"
    run = _peer("-m", "bench", "lerobot_fixture", "--hdf5", str(demos), "--out", str(out), "--episodes", "2")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    reader = open_reader(out)
    infos = scan_episodes(reader, ["left", "top"], 2)
    for info, path in zip(infos, sorted(demos.glob("*.hdf5")), strict=True):
        ep = episode_io.read_episode(path)
        np.testing.assert_array_equal(info.qpos, ep.qpos)
        frames = reader.frames(info, "top", 0, info.length).astype(np.int16)
        assert np.abs(frames - ep.images["top"]).mean() < 8
