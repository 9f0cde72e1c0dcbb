"""A tiny real MuJoCo task for fast collection tests: a two-joint pusher slides a box onto a goal.

The scene is a real MJCF (a table, a free box, a pusher on an x slide and a z slide, three cameras)
and the expert a real joint-space plan replayed through the position actuators, so collection runs
the same code path as on the real tasks in a fraction of the time (60 control steps, 2-D state).

Box placement: x in U[0.00, 0.12], y in U[-0.04, 0.04] (metres). The expert has a deliberate flaw on
every seed with ``seed % 4 == 3``: it stops pushing short of the goal, so those episodes fail in the
simulator (not by fiat) and the failure handling of ``collect`` is exercised deterministically.

Register it in a test with ``monkeypatch.setitem(registry.TASKS, "tiny", "tiny_task:TinyTask")``.
"""

from __future__ import annotations  # noqa: I001  (maeselect must be imported before mujoco)

import maeselect  # noqa: F401  (sets MUJOCO_GL)
import mujoco
import numpy as np

from maeselect.sim.base import Task

TINY_TASKS = {"tiny": "tiny_task:TinyTask", "tiny_broken": "tiny_task:TinyBrokenTask"}
"""Registry entries (task id -> "module:Class") for tests; ``tests/sim`` must be on sys.path."""
TINY_SIZE = 16
TINY_EPISODES = 6
"""A reference collection's size: seeds 0..6, with seed 3 failing by design."""

XML = """
<mujoco model="tiny_push">
  <option timestep="0.002"/>
  <visual><global offwidth="64" offheight="64"/></visual>
  <default><joint damping="10"/></default>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1"/>
    <geom name="table" type="plane" size="0.6 0.4 0.01" rgba="0.8 0.8 0.8 1" contype="1" conaffinity="1"/>
    <geom name="goal" type="box" pos="0.3 0 0.0005" size="0.05 0.1 0.0005" rgba="0.1 0.8 0.1 1"
          contype="0" conaffinity="0"/>
    <camera name="top_cam" pos="0.1 0 1.0" xyaxes="1 0 0 0 1 0"/>
    <camera name="side_cam" pos="0.1 -0.9 0.3" xyaxes="1 0 0 0 0.3 1"/>
    <camera name="front_cam" pos="0.9 0 0.35" xyaxes="0 1 0 -0.35 0 1"/>
    <body name="pusher_x">
      <joint name="slide_x" type="slide" axis="1 0 0" range="-0.2 0.45"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
      <body name="pusher_z">
        <joint name="slide_z" type="slide" axis="0 0 1" range="0 0.2"/>
        <!-- collides with the box (bit 2) but not with the table (bit 1) -->
        <geom name="pusher" type="box" size="0.01 0.06 0.03" pos="0 0 0.031" mass="0.2"
              rgba="0.2 0.2 0.9 1" contype="2" conaffinity="2"/>
      </body>
    </body>
    <body name="box" pos="0.1 0 0.025">
      <freejoint name="box"/>
      <geom name="box" type="box" size="0.025 0.025 0.025" mass="0.05" rgba="0.9 0.2 0.2 1"
            contype="3" conaffinity="3"/>
    </body>
  </worldbody>
  <actuator>
    <position name="x" joint="slide_x" kp="300" ctrlrange="-0.2 0.45"/>
    <position name="z" joint="slide_z" kp="300" ctrlrange="0 0.2"/>
  </actuator>
</mujoco>
"""

_START = np.array([-0.15, 0.10])
_GAP = 0.05  # pusher centre to box centre when placed behind it (half widths 0.01 + 0.025 + clearance)


class TinyTask(Task):
    """Push the box onto the green goal (|x - 0.3| < 0.05, |y| < 0.1). State/action: (slide_x, slide_z)."""

    task_id = "tiny"
    cameras = {"top": "top_cam", "side": "side_cam", "front": "front_cam"}
    default_cameras = ("top", "side")
    action_dim = 2
    state_dim = 2
    fps = 50
    episode_len = 60
    max_reward = 2
    reward_stages = ("touched", "on_goal")

    def _build(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        model = mujoco.MjModel.from_xml_string(XML)
        return model, mujoco.MjData(model)

    def _addr(self, joint: str) -> int:
        return int(self.model.jnt_qposadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, joint)])

    @staticmethod
    def _placement(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        return np.array([rng.uniform(0.0, 0.12), rng.uniform(-0.04, 0.04)])

    def _initialize(self, rng: np.random.Generator) -> None:
        x, y = rng.uniform(0.0, 0.12), rng.uniform(-0.04, 0.04)
        self.data.qpos[self._addr("slide_x")], self.data.qpos[self._addr("slide_z")] = _START
        self.data.ctrl[:] = _START
        box = self._addr("box")
        self.data.qpos[box : box + 7] = [x, y, 0.025, 1, 0, 0, 0]

    def get_qpos(self) -> np.ndarray:
        return self.data.qpos[[self._addr("slide_x"), self._addr("slide_z")]].copy()

    def get_qvel(self) -> np.ndarray:
        dof = [int(self.model.jnt_dofadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j)])
               for j in ("slide_x", "slide_z")]
        return self.data.qvel[dof].copy()

    def _apply_action(self, action: np.ndarray) -> None:
        self.data.ctrl[:] = action

    def box_xyz(self) -> np.ndarray:
        box = self._addr("box")
        return self.data.qpos[box : box + 3].copy()

    def reward(self) -> int:
        x, y, z = self.box_xyz()
        if abs(x - 0.3) < 0.05 and abs(y) < 0.1 and z < 0.05:
            return 2
        pusher = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "pusher")
        box = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "box")
        for c in self.data.contact[: self.data.ncon]:
            if {int(c.geom1), int(c.geom2)} == {pusher, box}:
                return 1
        return 0

    def expert_actions(self, seed: int) -> np.ndarray:
        """Joint-space plan (60, 2): go behind the box, lower, push onto the goal, lift."""
        return self._plan(seed, short=seed % 4 == 3)

    def _plan(self, seed: int, short: bool) -> np.ndarray:
        x, _ = self._placement(seed)
        push_to = 0.15 if short else 0.3 - 0.035  # short: the box stops about 7 cm before the goal
        keys = [(0, _START), (12, [x - _GAP, 0.10]), (20, [x - _GAP, 0.0]), (48, [push_to, 0.0]),
                (54, [push_to, 0.0]), (59, [push_to - 0.05, 0.10])]
        ts = np.arange(self.episode_len)
        kt = np.array([k[0] for k in keys], float)
        kv = np.array([k[1] for k in keys], float)
        return np.stack([np.interp(ts, kt, kv[:, j]) for j in range(2)], axis=1)


class TinyBrokenTask(TinyTask):
    """The tiny task with an expert that always stops short: every episode fails (for the try cap)."""

    task_id = "tiny_broken"

    def expert_actions(self, seed: int) -> np.ndarray:
        return self._plan(seed, short=True)
