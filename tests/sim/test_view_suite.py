"""The view-choice suite: each task builds, renders every camera alike, its expert succeeds, and the
divider hides the hidden object from exactly the cameras on the other side."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import maeselect  # noqa: F401  (MUJOCO_GL before mujoco)
from maeselect.sim import view_suite
from maeselect.sim.base import TaskError
from maeselect.sim.registry import TASKS, make

ROOT = Path(__file__).resolve().parents[2]
SEEN = 4
"""Pixels (at 32 px) that count as seen, as bench/view_visibility.py's default."""


@pytest.fixture(scope="module", params=view_suite.SUITE)
def task(request):
    t = make(request.param)
    yield t
    t.close()


def _hidden_body(task) -> str:
    return "box" if task.hidden == "box" else "container"


def _side_of(camera: str) -> str:
    return "left" if camera.startswith("left") else "right"


def test_the_suite_is_registered_with_its_roles():
    assert set(view_suite.SUITE) <= set(TASKS)
    roles = {t: make(t).role for t in view_suite.SUITE}
    assert roles == {"peek_pick": "tune", "peek_bin": "judge", "peek_two_bins": "judge"}


def test_cameras_on_an_arc_every_one_a_candidate(task):
    n = len(task.cameras)
    assert n >= 4 and n % 2 == 0  # half on each side: no camera looks along the divider
    assert task.default_cameras == tuple(task.cameras)  # a collection records every camera
    assert "wrist" not in task.cameras and len({_side_of(c) for c in task.cameras}) == 2
    centre = np.array([*view_suite.ARC_CENTRE, 0.0])
    dist = [np.linalg.norm(task.model.camera(c).pos - centre) for c in task.cameras]
    np.testing.assert_allclose(dist, dist[0], rtol=1e-3)  # one distance, one fovy: one object scale
    assert task.episode_len < 300  # shorter than box_in_bin's


def test_every_camera_renders_alike(task):
    task.reset(0)
    frames = {c: task.render(c, 16) for c in task.cameras}
    assert all(f.shape == (16, 16, 3) and f.dtype == np.uint8 for f in frames.values())
    brightness = np.array([f.mean() for f in frames.values()])
    assert brightness.max() / brightness.min() < 1.3, dict(zip(frames, brightness.round(1), strict=True))


def test_a_camera_the_task_lacks_lists_the_valid_ones(task):
    with pytest.raises(TaskError, match=r"unknown camera\(s\) \['top'\].*valid: \[.*'left\d+'"):
        task.reset(0, cameras=["top"], size=16)
    with pytest.raises(TaskError, match="valid"):
        task.render("wrist", 16)


@pytest.mark.parametrize("seed", [900000, 900001])  # the hidden object on the left, then the right
def test_the_divider_hides_the_object_from_the_other_side(task, seed):
    task.reset(seed)
    side = task.hidden_side()
    assert side == ("left" if seed == 900000 else "right")
    hidden = _hidden_body(task)
    for c in task.cameras:
        box_px, hidden_px = task.body_pixels(c, ["box", hidden], 32)
        if _side_of(c) == side:
            assert hidden_px >= SEEN, c
        else:
            assert hidden_px == 0, c
        assert hidden != "container" or box_px >= SEEN, c  # the box in front: every camera sees it


def test_the_decoy_stands_on_the_other_side():
    t = make("peek_two_bins")
    try:
        for seed in range(6):
            t.reset(seed)
            goal, decoy = t.data.mocap_pos[t._container_mocap], t.data.mocap_pos[t._decoy_mocap]
            assert np.sign(goal[1]) == -np.sign(decoy[1]) != 0
            # Each side's cameras see one bin: the goal on its side, the decoy on the other.
            for c in ("left45", "right45"):
                goal_px, decoy_px = t.body_pixels(c, ["container", "decoy"], 32)
                assert (goal_px > 0) == (_side_of(c) == t.hidden_side()) and (decoy_px > 0) != (goal_px > 0)
    finally:
        t.close()


def test_the_hidden_side_is_a_coin_and_stays_within_reach():
    t = view_suite.PeekBinTask()
    try:
        layouts = [t.sample_layout(np.random.default_rng(s)) for s in range(200)]
    finally:
        t.close()
    ys = np.array([lay.container_xy[1] for lay in layouts])
    assert 0.38 < (ys > 0).mean() < 0.62
    r = np.array([np.linalg.norm(lay.container_xy) for lay in layouts])
    assert r.min() >= t.hidden_r[0] - 1e-9 and r.max() <= t.hidden_r[1] + 1e-9


def test_expert_succeeds_and_a_blind_guess_is_another_plan(task):
    for seed in (100000, 100001):
        plan = task.expert_actions(seed)
        assert plan.shape == (task.episode_len, 7)
        task.reset(seed)
        rewards = [task.step(a).reward for a in plan]
        assert task.success() and max(rewards) == task.max_reward, (task.task_id, seed, max(rewards))
        # What a camera on the other side can plan: the same side, the middle of its region.
        blind = task.blind_actions(seed)
        assert blind.shape == plan.shape and np.abs(blind - plan).max() > 0.01


def test_make_configs_names_the_suites_cameras():
    spec = importlib.util.spec_from_file_location("make_configs", ROOT / "scripts" / "make_configs.py")
    mc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mc)
    for task_id in view_suite.SUITE:
        cls = type(make(task_id))
        assert mc.SUITE[task_id]["cameras"] == list(cls.default_cameras)
        assert set(mc.SUITE[task_id]["views"]) <= set(cls.cameras)
