"""The MAE-Select checkpoint committed for ``make demo`` (demo_policy/) loads with today's code and
acts: a real episode of box_in_bin in MuJoCo, the policy choosing its camera chunk by chunk. Its
record says how it was made, and the file stays small."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from maeselect.eval.rollout import run_episode
from maeselect.policy import CheckpointPolicy
from maeselect.sim import registry

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "demo_policy"
CKPT = FOLDER / "mae_select_box_in_bin.ckpt"

pytestmark = pytest.mark.skipif(
    not CKPT.is_file(), reason="demo_policy/mae_select_box_in_bin.ckpt not made yet (demo_policy/README.md)"
)


def test_the_committed_checkpoint_loads_and_chooses_its_camera():
    assert CKPT.stat().st_size < 8 * 2**20  # a few MB: it lives in git
    policy = CheckpointPolicy.from_checkpoint(CKPT, seed=100000)
    assert policy.task == "box_in_bin" and policy.selecting and policy.cameras == ["top", "left"]
    assert policy.train_seeds == list(range(50))  # evaluation refuses those initial states
    task = registry.make("box_in_bin")
    rec, _ = run_episode(policy, task, 100000)
    assert rec.reason is None and rec.steps == task.episode_len
    # One camera a chunk, always one of its two, chosen by the selector (not forced).
    assert all(len(v) == 1 and v[0] in ("top", "left") for v in rec.views)
    assert len(rec.views) == task.episode_len // policy.chunk_size
    assert np.isfinite(rec.max_reward)


def test_the_record_says_how_it_was_made():
    made = json.loads((FOLDER / "mae_select_box_in_bin.json").read_text())
    for key in ("commands", "commit", "data", "train_seed", "evaluation"):
        assert key in made, key
    assert all(c.startswith("python cli.py ") for c in made["commands"])
    assert len(made["commit"]) == 40
    for config in ("mae_size.yaml", "policy_size.yaml", "make.sh", "slim.py"):
        assert (FOLDER / config).is_file() and config in (FOLDER / "README.md").read_text()
    ev = made["evaluation"]
    assert ev["successes"] >= 1 and ev["n_episodes"] >= 10  # the point of committing it
