"""The RLBench stand-ins: resets, scripted experts, success on crafted states, cameras, collection."""

from __future__ import annotations

import json

import h5py
import mujoco
import numpy as np
import pytest

import maeselect  # noqa: F401  (MUJOCO_GL before mujoco)
from maeselect.sim import arm as arm_lib
from maeselect.sim import phone_on_base, pick_up_cup, take_umbrella, unplug_charger
from maeselect.sim.base import TaskError
from maeselect.sim.collect import collect
from maeselect.sim.registry import make
from maeselect.sim.rlbench_tasks import StandInTask

TASK_IDS = ["phone_on_base", "pick_up_cup", "take_umbrella", "unplug_charger"]
CAMERAS = {
    "phone_on_base": (("front", "wrist"), ("front", "wrist")),
    "pick_up_cup": (("front", "wrist"), ("front", "wrist")),
    "take_umbrella": (("front", "wrist"), ("front", "wrist")),
    "unplug_charger": (("front", "top", "wrist"), ("top", "wrist")),
}
"""task -> (all cameras, the paper's pair = default_cameras)."""


@pytest.fixture(scope="module", params=TASK_IDS)
def task(request):
    t = make(request.param)
    yield t
    t.close()


@pytest.fixture(scope="module")
def phone():
    t = make("phone_on_base")
    yield t
    t.close()


@pytest.fixture(scope="module")
def cups():
    t = make("pick_up_cup")
    yield t
    t.close()


@pytest.fixture(scope="module")
def umbrella():
    t = make("take_umbrella")
    yield t
    t.close()


@pytest.fixture(scope="module")
def charger():
    t = make("unplug_charger")
    yield t
    t.close()


def _state(task) -> np.ndarray:
    d, m = task.data, task.model
    return np.concatenate([d.qpos, d.qvel, d.mocap_pos.ravel(), d.mocap_quat.ravel(), m.geom_rgba.ravel()])


def _hold(task, steps: int = 5) -> list:
    """Step with the arm held at its reset pose; return the step results."""
    return [task.step(arm_lib.HOME_QPOS) for _ in range(steps)]


def _red_fraction(img: np.ndarray) -> float:
    """Fraction of clearly red pixels (the target cup; nothing else in the scenes is red)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return float(((r > 110) & (g < 80) & (b < 80) & (r > 2 * g)).mean())


def test_registry_classes_share_one_base():
    for task_id in TASK_IDS:
        cls = type(make(task_id))
        assert issubclass(cls, StandInTask) and cls.task_id == task_id


def test_interface_attributes(task):
    all_cams, pair = CAMERAS[task.task_id]
    assert tuple(sorted(task.cameras)) == all_cams and task.default_cameras == pair
    assert task.action_dim == task.state_dim == 7
    assert task.fps == 50 and task.physics_steps_per_control == 10
    assert 2 * 20 <= task.episode_len <= 250  # two chunks of T = 20 fit; RLBench-like length
    assert len(task.reward_stages) == task.max_reward == 4
    obs = task.reset(0)
    assert obs["qpos"].shape == obs["qvel"].shape == (7,)
    np.testing.assert_allclose(obs["qpos"], arm_lib.HOME_QPOS, atol=1e-9)
    assert task.reward() == 0 and not task.success()


def test_reset_same_seed_identical_other_seed_different(task):
    task.reset(3)
    a = _state(task)
    task.step(arm_lib.HOME_QPOS)  # dirty the state in between
    task.reset(4)
    c = _state(task)
    task.reset(3)
    b = _state(task)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_initial_state_is_at_rest(task):
    """Objects are placed resting, so nothing moves before the robot does (a leaning umbrella too)."""
    task.reset(7)
    objects = slice(8, None)  # after the 6 arm joints and 2 fingers
    before = task.data.qpos[objects].copy()
    results = _hold(task, 25)
    assert np.abs(task.data.qpos[objects] - before).max() < 3e-3
    assert not any(r.success for r in results) and task.unstable() is None


@pytest.mark.parametrize("seed", [0, 13])
def test_expert_succeeds(task, seed):
    task.reset(seed)
    before = _state(task)
    actions = task.expert_actions(seed)
    np.testing.assert_array_equal(before, _state(task))  # planning touches no task state
    assert actions.shape == (task.episode_len, task.action_dim)
    assert np.isfinite(actions).all() and (actions[:, 6] >= 0).all() and (actions[:, 6] <= 1).all()
    rewards, success = [], False
    for a in actions:
        r = task.step(a)
        rewards.append(r.reward)
        success |= r.success
    assert success and max(rewards) == task.max_reward
    assert task.unstable() is None
    firsts = [next(i for i, r in enumerate(rewards) if r >= s) for s in range(1, 5)]
    assert firsts == sorted(firsts)  # the stages are reached in order


# -- Phone On Base ----------------------------------------------------------------------------------
def test_phone_in_recess_counts_beside_or_across_not(phone):
    t = phone
    t.reset(2)
    rest = t.base_point([0.0, 0.0, phone_on_base.BASE_FLOOR + phone_on_base.PHONE_HALF[2]])
    yaw = t.base_yaw()
    # Within the tolerances (off centre by 4 mm, turned 0.05 rad) and either way round: placed.
    for dyaw in (0.05, np.pi - 0.05):
        t.set_phone_pose(rest + np.array([0.004, -0.002, 0.0]), yaw + dyaw)
        results = _hold(t, 10)
        assert all(r.success for r in results[3:]) and t.reward() == 4
    # Still moving fast: not placed.
    dadr = t.model.joint("phone_joint").dofadr[0]
    t.data.qvel[dadr : dadr + 3] = [0.0, 0.2, 0.0]
    mujoco.mj_forward(t.model, t.data)
    assert not t.success()
    # On the table beside the base: not placed.
    t.set_phone_pose(t.base_point([0.0, 0.12, phone_on_base.PHONE_HALF[2]]), yaw)
    assert not any(r.success for r in _hold(t, 10))
    # Across the recess, a quarter turn off: it lies on the rim, not in the recess.
    t.set_phone_pose(rest + np.array([0.0, 0.0, 0.01]), yaw + np.pi / 2)
    results = _hold(t, 30)
    assert t.data.xpos[t._phone_body][2] > rest[2] + 0.003
    assert not any(r.success for r in results)


def test_phone_held_over_base_does_not_count(phone):
    t = phone
    seed = 4
    actions = t.expert_actions(seed)
    t.reset(seed)
    for a in actions[:193]:  # carried over the base and lowered, not yet released
        r = t.step(a)
    assert t.grasped(t._phone_geoms) and not r.success and r.reward < 4


def test_phone_reward_stages(phone):
    t = phone
    seed = 1
    actions = t.expert_actions(seed)
    t.reset(seed)
    rewards = [t.step(a).reward for a in actions[:120]]
    assert rewards[0] == 0
    assert rewards[70] == 1  # around the phone, fingers still open
    assert 2 in rewards[80:95] and rewards[-1] == 3  # closed on it, then lifted


# -- Pick Up Cup ------------------------------------------------------------------------------------
def test_target_cup_lifted_counts_distractor_not(cups):
    t = cups
    t.reset(5)
    assert not any(r.success for r in _hold(t))
    xy = t.data.xpos[t.model.body("distractor0").id][:2].copy()
    t.set_cup_pose(np.array([*xy, pick_up_cup.CUP_HALF_HEIGHT + 0.08]), "distractor0")
    mujoco.mj_forward(t.model, t.data)
    assert t.cup_bottom("distractor0") > 0.07
    assert not t.success() and t.reward() < 4  # a distractor up in the air does not count
    xy = t.data.xpos[t._cup_body][:2].copy()
    t.set_cup_pose(np.array([*xy, pick_up_cup.CUP_HALF_HEIGHT + pick_up_cup.LIFT_HEIGHT + 0.005]))
    mujoco.mj_forward(t.model, t.data)
    assert t.success() and t.reward() == 4
    t.set_cup_pose(np.array([*xy, pick_up_cup.CUP_HALF_HEIGHT + pick_up_cup.LIFT_HEIGHT - 0.01]))
    mujoco.mj_forward(t.model, t.data)
    assert not t.success()  # lifted, but not high enough


def test_cups_have_distinct_colours_target_always_red(cups):
    t = cups
    seen = set()
    for seed in range(6):
        t.reset(seed)
        names = ("cup", "distractor0", "distractor1")
        colours = [tuple(np.round(t.model.geom(f"{n}_geom").rgba, 3)) for n in names]
        assert colours[0] == pick_up_cup.TARGET_RGBA and len(set(colours)) == 3
        seen.update(colours[1:])
        layout = t.sample_layout(np.random.default_rng(seed))
        xys = [layout.target_xy, *layout.distractors]
        assert min(np.linalg.norm(a - b) for i, a in enumerate(xys) for b in xys[:i]) >= pick_up_cup.MIN_GAP
    assert len(seen) > 2  # the distractors' colours vary with the seed


def test_views_front_sees_cups_wrist_sees_target_close(cups):
    t = cups
    seed = 3
    actions = t.expert_actions(seed)
    t.reset(seed)
    front0, wrist0 = _red_fraction(t.render("front", 96)), _red_fraction(t.render("wrist", 96))
    for a in actions[:65]:  # come down around the target
        t.step(a)
    wrist_grasp = _red_fraction(t.render("wrist", 96))
    assert front0 > 0.003  # the front camera sees the red cup on the table
    assert wrist_grasp > 0.05 and wrist_grasp > 5 * wrist0  # the wrist camera sees it up close


# -- Take Umbrella ----------------------------------------------------------------------------------
def test_umbrella_tip_above_rim_counts(umbrella):
    t = umbrella
    t.reset(6)
    rim = t.stand_rim()
    assert t.tip_height() < rim and not t.success()  # leaning in the stand
    c = t.data.mocap_pos[t._stand_mocap]
    t.set_umbrella_pose(np.array([c[0], c[1], rim + take_umbrella.OUT_MARGIN + 0.002]))
    mujoco.mj_forward(t.model, t.data)
    assert t.success() and t.reward() == 4
    t.set_umbrella_pose(np.array([c[0], c[1], rim - 0.03]))  # lifted, the tip still in the tube
    mujoco.mj_forward(t.model, t.data)
    assert not t.success()
    # Knocked over: lying on the table, however its handle lies.
    t.set_umbrella_pose(np.array([c[0] + 0.1, c[1], 0.02]), tilt=np.pi / 2)
    mujoco.mj_forward(t.model, t.data)
    assert not t.success()


def test_umbrella_leans_in_stand(umbrella):
    t = umbrella
    for seed in (0, 1):
        t.reset(seed)
        axis = t.data.xmat[t._umbrella_body].reshape(3, 3)[:, 2]
        assert np.arccos(axis[2]) == pytest.approx(take_umbrella.lean_angle(), abs=0.02)
        floor = take_umbrella.STAND_FLOOR
        assert t.tip_height() == pytest.approx(floor, abs=0.002)


# -- Unplug Charger ---------------------------------------------------------------------------------
def test_charger_pulled_out_past_distance_counts(charger):
    t = charger
    t.reset(8)
    assert t.pulled_out() == 0.0 and not t.success()
    t.set_pulled_out(unplug_charger.UNPLUG_DIST + 0.005)
    mujoco.mj_forward(t.model, t.data)
    assert t.success() and t.reward() == 4
    t.set_pulled_out(unplug_charger.UNPLUG_DIST - 0.015)
    mujoco.mj_forward(t.model, t.data)
    assert not t.success() and t.reward() == 3  # loosened, prongs still in


def test_charger_held_by_friction_until_pulled(charger):
    """A pull below the friction loss does not move it; a stronger one slides it out along the axis."""
    t = charger
    t.reset(9)
    body = t._charger_body
    start = t.data.xpos[body].copy()
    axis = t._axis()
    t.data.xfrc_applied[body, :3] = -axis * 0.5 * unplug_charger.FRICTION_LOSS
    _hold(t, 25)
    assert t.pulled_out() < 1e-3
    t.data.xfrc_applied[body, :3] = -axis * 4 * unplug_charger.FRICTION_LOSS
    results = _hold(t, 25)
    t.data.xfrc_applied[body] = 0.0
    moved = t.data.xpos[body] - start
    assert t.pulled_out() > unplug_charger.UNPLUG_DIST and any(r.success for r in results)
    np.testing.assert_allclose(moved / np.linalg.norm(moved), -axis, atol=1e-6)  # along the socket axis


# -- all tasks --------------------------------------------------------------------------------------
def test_unknown_camera_lists_valid_ones(task):
    valid = ", ".join(repr(c) for c in CAMERAS[task.task_id][0])
    with pytest.raises(TaskError, match=rf"valid: \[{valid}\]"):
        task.reset(0, cameras=["left"])
    with pytest.raises(TaskError, match="valid"):
        task.render("nope", 32)


def test_wrong_action_shape(task):
    task.reset(0)
    with pytest.raises(TaskError, match=r"expected \(7,\)"):
        task.step(np.zeros(6))


def test_renders_uint8_all_cameras(task):
    obs = task.reset(0, cameras=list(task.cameras), size=48)
    for cam in task.cameras:
        img = obs["images"][cam]
        assert img.shape == (48, 48, 3) and img.dtype == np.uint8 and img.std() > 5


def test_collect_round_trip(task, tmp_path):
    meta = collect(task.task_id, tmp_path, episodes=1, image_size=32, workers=1, progress=False)
    cams = list(task.default_cameras)
    assert meta["cameras"] == cams and meta["expert_success_rate"] == 1.0
    assert json.loads((tmp_path / "meta.json").read_text())["task"] == task.task_id
    files = sorted(tmp_path.glob("episode_*.hdf5"))
    assert len(files) == 1
    length = task.episode_len
    with h5py.File(files[0], "r") as f:
        assert f["/observations/qpos"].shape == f["/observations/qvel"].shape == (length, 7)
        assert f["/action"].shape == (length, 7)
        assert sorted(f["/observations/images"]) == sorted(cams)
        for c in cams:
            img = f[f"/observations/images/{c}"]
            assert img.shape == (length, 32, 32, 3) and img.dtype == np.uint8
        assert bool(f.attrs["success"]) and f.attrs["task"] == task.task_id and bool(f.attrs["sim"])
        np.testing.assert_allclose(f["/action"][:], task.expert_actions(int(f.attrs["seed"])), atol=1e-6)
