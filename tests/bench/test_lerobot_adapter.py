"""A policy trained by the real ``lerobot-train`` runs in our simulator through the adapter
(bench/peers/lerobot/evaluate.py) and reports in our eval.json format. Slow: it needs the peer venv
(`make peers`), trains LeRobot's ACT for two steps at the peer-baseline size and rolls out one episode."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PEER = ROOT / "bench" / "peers" / "lerobot"
PEER_PY = PEER / ".venv" / "bin" / "python"

pytestmark = pytest.mark.slow

ENV = {
    "PATH": f"{PEER / '.venv' / 'bin'}:/usr/bin:/bin",
    "OMP_NUM_THREADS": "1",
    "HF_HUB_OFFLINE": "1",
    "MUJOCO_GL": "egl",
    "SAVE_FREQ": "2",
}


def _run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    run = subprocess.run(list(args), capture_output=True, text=True, timeout=900, env=ENV, cwd=ROOT)
    if check:
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return run


def _evaluate(ckpt: Path, work: Path, out: Path, *extra: str, check: bool = True):
    return _run(str(PEER_PY), "-m", "bench", "lerobot_evaluate", "--checkpoint", str(ckpt),
                "--task", "phone_on_base",
                "--data", str(work / "data"), "--out", str(out), "--episodes", "1", "--no-progress", *extra,
                check=check)


@pytest.fixture(scope="module")
def act_checkpoint(tmp_path_factory):
    if not PEER_PY.exists():
        pytest.skip(f"the LeRobot peer venv {PEER_PY} is not built: run `make peers`")
    from maeselect.data.lerobot_export import export_lerobot
    from maeselect.sim.collect import collect

    work = tmp_path_factory.mktemp("peer")
    # 72 px: the frame size of our CPU rows (the Diffusion row centre-crops 64 of it)
    collect("phone_on_base", work / "data", episodes=2, cameras=["front", "wrist"], image_size=72, seed=0,
            workers=1, progress=False)
    export = export_lerobot(work / "data", work / "export", cameras=["front"], progress=False)
    _run("bash", str(PEER / "train.sh"), "act", str(export), str(work / "run"), "2")
    return work, work / "run" / "checkpoints" / "000002" / "pretrained_model"


def test_a_lerobot_act_checkpoint_evaluates_in_our_simulator(act_checkpoint, tmp_path):
    work, ckpt = act_checkpoint
    out = tmp_path / "eval"
    _evaluate(ckpt, work, out)
    rep = json.loads((out / "eval.json").read_text())
    assert rep["complete"] and rep["method"] == "lerobot_act" and rep["checkpoint"] == str(ckpt)
    assert rep["cameras"] == ["front"] and rep["settings"]["image_size"] == 72
    assert rep["settings"]["chunk_size"] == 20 and rep["seeds"] == [100000]
    assert rep["n_episodes"] == 1 and rep["ci95"][0] <= rep["success_rate"] <= rep["ci95"][1]
    assert list(rep["stage_fractions"]) == ["reached", "grasped", "lifted", "placed"]
    (ep,) = rep["episodes"]
    assert ep["reason"] is None, ep["reason"]
    # Every query answered a whole chunk of 20 from one front frame: 240 steps in 12 chunks.
    n_chunks = -(-ep["steps"] // 20)
    assert ep["views"] == [["front"]] * n_chunks and ep["renders"] == n_chunks


def test_the_adapter_refuses_seeds_the_policy_was_trained_on(act_checkpoint, tmp_path):
    work, ckpt = act_checkpoint
    run = _evaluate(ckpt, work, tmp_path / "eval", "--seed", "1", check=False)
    assert run.returncode != 0 and "were used for training demonstrations" in run.stderr, run.stderr[-2000:]
    assert not (tmp_path / "eval" / "eval.json").exists()
