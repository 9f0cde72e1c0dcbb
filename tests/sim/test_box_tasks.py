"""The single-arm box tasks: resets, scripted expert, success on crafted states, cameras, renders."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import maeselect  # noqa: F401  (MUJOCO_GL before mujoco)
from maeselect.sim import arm as arm_lib
from maeselect.sim import box_tasks
from maeselect.sim.base import TaskError
from maeselect.sim.registry import make

TASK_IDS = ["box_in_cabinet", "box_in_bin", "box_in_bin_disturbance", "box_in_bin_screen"]


@pytest.fixture(scope="module", params=TASK_IDS)
def task(request):
    t = make(request.param)
    yield t
    t.close()


@pytest.fixture(scope="module")
def cabinet():
    t = make("box_in_cabinet")
    yield t
    t.close()


def _state(task) -> np.ndarray:
    d = task.data
    return np.concatenate([d.qpos, d.qvel, d.mocap_pos.ravel(), d.mocap_quat.ravel()])


def _hold(task, steps: int = 5) -> list:
    """Step with the arm held at its reset pose; return the step results."""
    return [task.step(arm_lib.HOME_QPOS) for _ in range(steps)]


def _arm_at(task, pos: np.ndarray, gripper: float) -> np.ndarray:
    """7-D arm command putting the level gripper's ``ee`` at ``pos`` (IK from the reset pose)."""
    q, err = task.arm.solve_ik(pos, arm_lib.radial_quat(pos[:2]), arm_lib.HOME_QPOS)
    assert err < 1e-4
    return np.append(q, gripper)


def _red_fraction(img: np.ndarray) -> float:
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return float(((r > 110) & (g < 80) & (b < 80) & (r > 2 * g)).mean())


def test_registry_classes_share_one_base():
    for task_id in TASK_IDS:
        cls = type(make(task_id))
        assert issubclass(cls, box_tasks.BoxTask)
        assert cls.task_id == task_id
    assert issubclass(box_tasks.BoxInBinDisturbanceTask, box_tasks.BoxInBinTask)


def test_interface_attributes(task):
    assert task.action_dim == task.state_dim == 7
    assert task.fps == 50 and task.physics_steps_per_control == 10
    assert task.episode_len >= 250
    assert task.default_cameras == ("top", "left")
    assert {"top", "left", "wrist"} <= set(task.cameras)
    assert len(task.reward_stages) == task.max_reward == 4
    obs = task.reset(0)
    assert obs["qpos"].shape == obs["qvel"].shape == (7,)
    np.testing.assert_allclose(obs["qpos"], arm_lib.HOME_QPOS, atol=1e-9)


def test_reset_same_seed_identical_other_seed_different(task):
    task.reset(3)
    a = _state(task)
    task.step(arm_lib.HOME_QPOS)  # dirty the state in between
    task.reset(3)
    b = _state(task)
    task.reset(4)
    c = _state(task)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_placement_within_documented_regions(task):
    for seed in range(30):
        layout = task.sample_layout(np.random.default_rng(seed))
        (x0, x1), (y0, y1) = task.box_region
        assert x0 <= layout.box_xy[0] <= x1 and y0 <= layout.box_xy[1] <= y1
        (x0, x1), (y0, y1) = task.container_region
        assert x0 <= layout.container_xy[0] <= x1 and y0 <= layout.container_xy[1] <= y1
        assert len(layout.distractors) == task.num_distractors
        cubes = [layout.box_xy] + [xy for xy, _ in layout.distractors]
        for i in range(len(cubes)):
            for j in range(i):
                assert np.linalg.norm(cubes[i] - cubes[j]) >= 0.08


def test_disturbance_has_distractors_of_other_colours():
    t = make("box_in_bin_disturbance")
    assert t.num_distractors >= 2
    colours = {tuple(np.round(t.model.geom("box_geom").rgba, 3))}
    for i in range(t.num_distractors):
        colours.add(tuple(np.round(t.model.geom(f"distractor{i}_geom").rgba, 3)))
    assert len(colours) == t.num_distractors + 1
    t.reset(0)
    p0 = t.data.xpos[t.model.body("distractor0").id].copy()
    t.reset(1)
    assert not np.allclose(p0, t.data.xpos[t.model.body("distractor0").id])


@pytest.mark.parametrize("seed", [0, 11])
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
    # The stages are reached in order: the first step at each stage increases.
    firsts = [next(i for i, r in enumerate(rewards) if r >= s) for s in range(1, 5)]
    assert firsts == sorted(firsts)
    if task.num_distractors:
        for i in range(task.num_distractors):
            assert not task.box_placed(task.model.geom(f"distractor{i}_geom").id)


def test_box_inside_container_counts_on_table_not(task):
    task.reset(5)
    c = task.data.mocap_pos[task._container_mocap]
    assert not any(r.success for r in _hold(task)) and task.reward() < 4
    task.set_box_pose(np.array([c[0], c[1], box_tasks.BOX_HALF]))
    mujoco.mj_forward(task.model, task.data)
    assert task.success() and task.reward() == 4
    assert all(r.success for r in _hold(task))
    # Inside but still moving fast: not placed.
    task.data.qvel[task._box_dadr : task._box_dadr + 3] = [0.0, 0.0, 0.5]
    mujoco.mj_forward(task.model, task.data)
    assert not task.success()
    # Just outside the container's footprint, on the table: not placed.
    task.set_box_pose(np.array([c[0], c[1] + 0.14, box_tasks.BOX_HALF]))
    mujoco.mj_forward(task.model, task.data)
    assert not task.success()


def test_distractor_in_bin_does_not_count():
    t = make("box_in_bin_disturbance")
    t.reset(2)
    t.set_box_pose(t.container_point([-0.035, -0.035, box_tasks.BOX_HALF]), which="distractor0")
    results = _hold(t)
    assert t.box_placed(t.model.geom("distractor0_geom").id)  # it is in the bin ...
    assert not any(r.success for r in results) and t.reward() < 4  # ... but only the target counts
    t.set_box_pose(t.container_point([0.035, 0.035, box_tasks.BOX_HALF]))
    assert all(r.success for r in _hold(t))


def test_box_on_cabinet_roof_does_not_count(cabinet):
    cabinet.reset(1)
    c = cabinet.data.mocap_pos[cabinet._container_mocap]
    roof_top = cabinet.height + box_tasks.WALL
    cabinet.set_box_pose(np.array([c[0], c[1], roof_top + box_tasks.BOX_HALF]))
    results = _hold(cabinet, 10)
    assert cabinet.data.xpos[cabinet._box_body][2] > roof_top  # it rests on the roof
    assert not any(r.success for r in results)


def test_box_in_cabinet_still_held_does_not_count(cabinet):
    t = cabinet
    t.reset(6)
    c = t.container_point([0.0, 0.0, 0.0])
    yaw = float(np.arctan2(c[1], c[0]))
    hold = _arm_at(t, np.array([c[0], c[1], t.grasp_z]), 1.0)
    t.arm.set_qpos(t.data, hold)
    t.set_box_pose(np.array([c[0], c[1], box_tasks.BOX_HALF]), yaw=yaw)
    hold[6] = 0.0
    results = [t.step(hold) for _ in range(25)]
    assert results[0].success  # resting inside, the fingers still on their way
    assert all(t._finger_touch(t._box_geom)) and t.reward() == 2  # inside, resting, but held ...
    assert not any(r.success for r in results[-10:])  # ... does not count
    hold[6] = 1.0
    assert any(t.step(hold).success for _ in range(25))  # let go: placed


def test_reward_stages_on_crafted_states(cabinet):
    """Open gripper around the box -> reached; a sudden close -> grasped; raise it -> lifted."""
    t = cabinet
    t.reset(0)
    assert t.reward() == 0
    box = t.data.xpos[t._box_body].copy()
    grasp = _arm_at(t, np.array([box[0], box[1], t.grasp_z]), 1.0)
    t.arm.set_qpos(t.data, grasp)
    mujoco.mj_forward(t.model, t.data)
    assert t.reward() == 1
    grasp[6] = 0.0
    rewards = [t.step(grasp).reward for _ in range(25)]
    assert rewards[-1] == 2 and t.get_qpos()[6] > 0.3  # the fingers stop on the box, not through it
    lift = _arm_at(t, np.array([box[0], box[1], t.grasp_z + 0.06]), 0.0)
    for i in range(1, 21):  # raise it over 0.4 s
        r = t.step(grasp + (lift - grasp) * i / 20)
    assert r.reward == 3 and t.data.xpos[t._box_body][2] > box[2] + 0.04


def test_unknown_camera_lists_valid_ones(task):
    with pytest.raises(TaskError, match=r"valid: \['left', 'top', 'wrist'\]"):
        task.reset(0, cameras=["front"])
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
    assert task.render("top", 32, 40).shape == (32, 40, 3)


def test_top_camera_cannot_see_box_in_cabinet_left_can(cabinet):
    t = cabinet
    t.reset(0)
    on_table_top = _red_fraction(t.render("top", 128))
    c = t.data.mocap_pos[t._container_mocap].copy()
    t.set_box_pose(np.array([c[0], c[1], box_tasks.BOX_HALF]), yaw=float(np.arctan2(c[1], c[0])))
    mujoco.mj_forward(t.model, t.data)
    inside_top = _red_fraction(t.render("top", 128))
    inside_left = _red_fraction(t.render("left", 128))
    assert on_table_top > 0.002
    assert inside_top < 0.05 * on_table_top
    assert inside_left > 0.001


def test_screen_hides_the_bin_from_left_not_from_top():
    """The point of box_in_bin_screen: `left` sees the box and never the bin, `top` sees both. The
    same layouts without the screen (box_in_bin's scene) show `left` the bin."""
    screen, plain = make("box_in_bin_screen"), make("box_in_bin")
    try:
        for seed in range(4):
            layout = screen.sample_layout(np.random.default_rng(seed))
            for t in (screen, plain):
                t.reset(seed)
                t.data.mocap_pos[t._container_mocap] = [*layout.container_xy, 0.0]
                t.data.mocap_quat[t._container_mocap] = box_tasks._yaw_quat(layout.container_yaw)
                mujoco.mj_forward(t.model, t.data)
            assert screen.body_pixels("left", ["container"], 96) == [0]
            assert plain.body_pixels("left", ["container"], 96)[0] > 20
            assert screen.body_pixels("top", ["container"], 96)[0] > 20
            assert screen.body_pixels("left", ["box"], 96)[0] > 10
    finally:
        screen.close()
        plain.close()


def test_body_pixels_sees_only_the_unoccluded_body_and_names_bad_bodies(cabinet):
    """Inside the roofed cabinet the box shows from `left`, through the glass side, as in its
    colour frames, and not from `top`, under the roof; an unknown body is an error naming the
    scene's bodies. (MuJoCo's segmentation alone draws the glass opaque.)"""
    t = cabinet
    t.reset(0)
    on_table = t.body_pixels("top", ["box", "container"], 64)
    assert on_table[0] > 0 and on_table[1] > on_table[0]
    c = t.data.mocap_pos[t._container_mocap].copy()
    t.set_box_pose(np.array([c[0], c[1], box_tasks.BOX_HALF]), yaw=float(np.arctan2(c[1], c[0])))
    mujoco.mj_forward(t.model, t.data)
    assert t.body_pixels("top", ["box"], 64) == [0]
    assert t.body_pixels("left", ["box"], 64)[0] > 0
    assert 0 < t.model.geom("cabinet_glass").rgba[3] < 0.5  # restored after the render
    assert t.render("top", 32).shape == (32, 32, 3)  # the colour renderer of that size still works
    with pytest.raises(TaskError, match="no body \\['bin'\\].*'container'"):
        t.body_pixels("top", ["bin"], 64)


def test_a_script_that_never_closes_its_task_exits_without_gl_errors(tmp_path):
    """Users' notebooks and scripts rarely call close(); their exit must not print EGLError tracebacks."""
    import os
    import subprocess
    import sys

    script = tmp_path / "render_and_exit.py"
    script.write_text(
        "from maeselect.sim.registry import make\n"
        "task = make('box_in_bin')\n"
        "obs = task.reset(seed=0, cameras=['top', 'left'], size=32)\n"
        "assert obs['images']['top'].shape == (32, 32, 3)\n"
        "print('rendered', task.renderer.renders)\n"
    )
    root = os.path.dirname(os.path.dirname(maeselect.__file__))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    assert "rendered 2" in done.stdout
    assert "Error" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr
