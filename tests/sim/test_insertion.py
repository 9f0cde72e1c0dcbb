"""The insertion task: seeded resets, ACT's conventions, reward stages on crafted states, the expert."""

from __future__ import annotations

import numpy as np
import pytest

from maeselect.sim.base import TaskError
from maeselect.sim.insertion import (
    PEG_RANGE,
    SOCKET_RANGE,
    InsertionTask,
    normalize_gripper,
    unnormalize_gripper,
)
from maeselect.sim.registry import make

AIR = 0.2  # height (m) well above the table for crafted mid-air states


@pytest.fixture(scope="module")
def task() -> InsertionTask:
    t = InsertionTask()
    yield t
    t.close()


def _full_state(task: InsertionTask) -> np.ndarray:
    return np.concatenate([task.data.qpos, task.data.qvel, task.data.ctrl])


def test_registry_builds_insertion():
    task = make("insertion")
    assert isinstance(task, InsertionTask)
    dims = (task.action_dim, task.state_dim, task.fps, task.episode_len, task.max_reward)
    assert dims == (14, 14, 50, 400, 4)
    assert task.physics_steps_per_control == 10  # 0.002 s physics step, 50 Hz control
    assert len(task.reward_stages) == task.max_reward
    assert set(task.default_cameras) == {"top", "front"} and task.cameras["front"] == "angle"


def test_same_seed_same_state_other_seed_differs(task):
    task.reset(3)
    first = _full_state(task)
    np.random.seed(123)  # global numpy state must not matter
    task.step(np.zeros(14))  # dirty the state between the two resets
    task.reset(3)
    np.testing.assert_array_equal(_full_state(task), first)
    task.reset(4)
    assert not np.array_equal(_full_state(task), first)


def test_placement_within_act_ranges(task):
    for seed in range(20):
        task.reset(seed)
        peg, socket = task.scene.object_poses(task.data)
        assert PEG_RANGE[0, 0] <= peg[0] <= PEG_RANGE[0, 1] and PEG_RANGE[1, 0] <= peg[1] <= PEG_RANGE[1, 1]
        assert SOCKET_RANGE[0, 0] <= socket[0] <= SOCKET_RANGE[0, 1]
        assert SOCKET_RANGE[1, 0] <= socket[1] <= SOCKET_RANGE[1, 1]
        assert peg[2] == socket[2] == 0.05
        np.testing.assert_array_equal(peg[3:], [1, 0, 0, 0])


def test_state_layout_and_gripper_normalisation(task):
    obs = task.reset(0)
    assert obs["qpos"].shape == obs["qvel"].shape == (14,) and obs["images"] == {}
    np.testing.assert_allclose(obs["qpos"][[1, 2, 4]], [-0.96, 1.16, -0.3])
    assert unnormalize_gripper(normalize_gripper(0.03)) == pytest.approx(0.03)
    hold = obs["qpos"].copy()
    for opening, check in ((1.0, lambda g: g > 0.9), (0.0, lambda g: g < 0.2)):
        action = hold.copy()
        action[[6, 13]] = opening
        for _ in range(25):
            qpos = task.step(action).obs["qpos"]
        assert check(qpos[6]) and check(qpos[13]), (opening, qpos[[6, 13]])
        # The two fingers of a gripper mirror each other.
        fingers = task.data.qpos[task.scene.finger_qpos]
        np.testing.assert_allclose(fingers[:, 0], -fingers[:, 1], atol=2e-3)


def test_bad_action_shape(task):
    task.reset(0)
    with pytest.raises(TaskError, match=r"\(14,\)"):
        task.step(np.zeros(7))


def test_reward_objects_on_table_apart(task):
    task.reset(0)
    task.set_objects([0.15, 0.5, 0.0099], [-0.15, 0.5, 0.0219])
    assert {frozenset({"peg", "table"}), frozenset({"socket", "table"})} <= task.contacts()
    assert task.reward() == 0 and not task.success()


def test_reward_peg_on_pin_in_air(task):
    task.reset(0)
    # Peg centre 0.0995 from the socket's: its end overlaps the pin's end face by 0.5 mm.
    task.set_objects([0.0995, 0.5, AIR], [0.0, 0.5, AIR])
    assert frozenset({"peg", "pin"}) in task.contacts()
    assert task.reward() == 4 and task.success()


def test_reward_peg_against_socket_wall(task):
    task.reset(0)
    # In the socket's mouth, pressed 0.5 mm into a side wall, short of the pin.
    task.set_objects([0.11, 0.5085, AIR], [0.0, 0.5, AIR])
    assert frozenset({"peg", "pin"}) not in task.contacts()
    assert task.reward() == 3 and not task.success()
    # The same contact while the socket rests on the table is not stage 3.
    task.set_objects([0.11, 0.5085, 0.0219], [0.0, 0.5, 0.0219])
    assert frozenset({"peg", "socket"}) in task.contacts()
    assert task.reward() == 0


def test_reward_peg_apart_in_air(task):
    task.reset(0)
    task.set_objects([0.2, 0.5, AIR], [0.0, 0.5, AIR])
    assert task.contacts() == set()
    assert task.reward() == 0


@pytest.mark.parametrize("seed", [1, 27])
def test_expert_replay_succeeds_through_every_stage(task, seed):
    actions = task.expert_actions(seed)
    assert actions.shape == (400, 14) and np.isfinite(actions).all()
    np.testing.assert_array_equal(task.expert_actions(seed), actions)  # deterministic
    task.reset(seed)
    rewards = np.array([task.step(a).reward for a in actions])
    assert task.unstable() is None
    assert rewards.max() == 4, f"seed {seed}: max reward {rewards.max()}"
    first = [int(np.argmax(rewards >= k)) for k in range(1, 5)]
    assert first == sorted(first), first  # stages reached in order: grasp, lift, meet, insert
    assert rewards[-1] == 4  # and the peg stays on the pin to the end


def test_unknown_camera_lists_valid_names(task):
    with pytest.raises(TaskError, match="front_close") as err:
        task.render("wrist", 32)
    assert "top" in str(err.value) and "right_pillar" in str(err.value)
    with pytest.raises(TaskError, match="valid"):
        task.reset(0, cameras=["top", "angle"])


def test_render_shapes_and_views_differ(task):
    obs = task.reset(0, cameras=["top", "front"], size=32)
    top, front = obs["images"]["top"], obs["images"]["front"]
    assert top.shape == front.shape == (32, 32, 3) and top.dtype == np.uint8
    assert not np.array_equal(top, front)
    wide = task.render("left_wrist", 24, 40)
    assert wide.shape == (24, 40, 3) and wide.dtype == np.uint8 and wide.std() > 0
