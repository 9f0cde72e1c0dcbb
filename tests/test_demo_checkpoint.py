"""The policy committed for ``make demo`` (demo_policy/) loads with today's code and acts: a real
episode of box_in_cabinet in MuJoCo, the policy choosing its camera chunk by chunk. Its record says
how it was made and what it scored, and the file stays small."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from maeselect.eval.rollout import run_episode
from maeselect.policy import CheckpointPolicy
from maeselect.sim import registry

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "demo_policy"
CKPT = FOLDER / "dp_select_box_in_cabinet.ckpt"


def test_the_committed_checkpoint_loads_and_chooses_its_camera():
    assert CKPT.stat().st_size < 16 * 2**20  # it lives in git: two Diffusion Policies and their EMA copies
    policy = CheckpointPolicy.from_checkpoint(CKPT, seed=100000)
    assert policy.task == "box_in_cabinet" and policy.selecting and list(policy.cameras) == ["top", "left"]
    assert policy.train_seeds == list(range(50))  # evaluation refuses those initial states
    task = registry.make("box_in_cabinet")
    rec, _ = run_episode(policy, task, 100000)
    assert rec.reason is None and rec.steps == task.episode_len
    # One camera a chunk, always one of its two, chosen by the selector (not forced).
    assert all(len(v) == 1 and v[0] in ("top", "left") for v in rec.views)
    assert len(rec.views) == task.episode_len // policy.chunk_size
    assert np.isfinite(rec.max_reward)


def test_the_record_says_how_it_was_made_and_that_it_solves_episodes():
    made = json.loads((FOLDER / "dp_select_box_in_cabinet.json").read_text())
    for key in ("commands", "commit", "data", "train_seed", "selector", "evaluation"):
        assert key in made, key
    runnable = ("python cli.py ", "python -m bench ", "python demo_policy/")
    assert all(c.startswith(runnable) for c in made["commands"])
    assert len(made["commit"]) == 40
    for name in ("policy_size.yaml", "make.sh", "slim.py"):
        assert (FOLDER / name).is_file() and name in (FOLDER / "README.md").read_text()
    ev = made["evaluation"]
    assert ev["successes"] >= 1 and ev["n_episodes"] >= 10  # the point of committing it
    assert ev["seeds"][0] >= 100000  # held-out initial states, not the demonstrations'
    lo, hi = ev["ci95"]  # the page quotes the record, not a figure typed once
    quoted = f"{ev['successes']}/{ev['n_episodes']} [{lo:.0%}, {hi:.0%}]"
    assert quoted in (FOLDER / "README.md").read_text(), quoted
    views = made["evaluation"]["view_counts"]["overall"]
    assert f"{views['left']} of {sum(views.values())} chunks" in (FOLDER / "README.md").read_text()
