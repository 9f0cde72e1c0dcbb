"""The shared scene and machinery of the RLBench stand-ins: the paper's four RLBench tasks in MuJoCo.

RLBench runs on CoppeliaSim, which cannot be installed here, so Phone On Base, Pick Up Cup, Take
Umbrella Out Of Stand and Unplug Charger are rebuilt as MuJoCo scenes on the single 6-DOF arm of
:mod:`maeselect.sim.arm` (the arm of the box tasks, not RLBench's Franka Panda). They keep each task's
essence and its camera pair, not RLBench's models, randomisation or success sensors; each task's
module says how it differs. One task a file:

- ``phone_on_base`` (:mod:`maeselect.sim.phone_on_base`): put a flat phone into a base's recess;
- ``pick_up_cup`` (:mod:`maeselect.sim.pick_up_cup`): lift the red cup from among other cups;
- ``take_umbrella`` (:mod:`maeselect.sim.take_umbrella`): lift a leaning umbrella out of its stand;
- ``unplug_charger`` (:mod:`maeselect.sim.unplug_charger`): pull a charger out of a wall socket.

World frame as in :mod:`maeselect.sim.box_tasks`: the table surface is z = 0, the arm's base at the
origin, +x away from the robot, +y to its left. Cameras (public name = scene name), square:

- ``front``: as RLBench's front camera, across the table facing the robot, at (0.75, 0, 0.38) looking
  at (0.12, 0, 0.08), fovy 45 (a task may move it: :attr:`StandInTask.front_camera`): the whole
  workspace and the arm, against a backdrop behind the robot that the box tasks' scene lacks;
- ``wrist``: on the gripper, looking forward between the fingers (fovy 75): the fine alignment;
- ``top`` (only where a task lists it): 0.8 m above (0.30, 0) looking straight down, fovy 45.

Physics differs from the box tasks' scene in one respect: elliptic friction cones with ``impratio`` 10
and 4 no-slip iterations. With the default pyramidal cones a thin object held at the fingertips (the
phone: 12 of its 14 mm between the fingers) creeps down at about 7 cm/s and is lost within a second;
with these settings the creep is below 0.1 mm/s.

A task's expert is a list of end-effector waypoints (position, orientation in the radial frame,
gripper opening) computed from the seed's layout, followed with a smooth start and stop at every
waypoint (:func:`eased_time`); damped-least-squares IK turns it into the joint plan that
:meth:`~maeselect.sim.base.Task.step` replays, as the box tasks' experts do.
"""

from __future__ import annotations

import abc
from collections.abc import Collection
from typing import Any

import mujoco
import numpy as np

from maeselect.sim import arm as arm_lib
from maeselect.sim.base import Task
from maeselect.sim.waypoints import Waypoint, interpolate

FRONT_CAMERA = (0.75, 0.0, 0.38)
FRONT_TARGET = (0.12, 0.0, 0.08)
TOP_CAMERA = (0.30, 0.0, 0.8)
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
"""Waypoint orientation in the radial frame: gripper level, pointing away from the base."""
REST_SPEED = 0.05
"""Speed (m/s) below which a released object counts as resting."""


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (4,) wxyz of a rotation by ``yaw`` about the world z axis."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of two wxyz quaternions (4,)."""
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def wrap(angle: float, period: float = 2 * np.pi) -> float:
    """``angle`` shifted by a multiple of ``period`` into [-period / 2, period / 2)."""
    return float((angle + period / 2) % period - period / 2)


def radial_yaw(xy: np.ndarray) -> float:
    """Yaw (rad) of the direction from the arm's base to ``xy`` (2,)."""
    return float(np.arctan2(xy[1], xy[0]))


def box_geom(name: str, pos: tuple[float, ...], half: tuple[float, ...], rgba: str, extra: str = "") -> str:
    """MJCF of a box geom at ``pos`` with half sizes ``half``."""
    return (
        f'<geom name="{name}" type="box" pos="{pos[0]:.6g} {pos[1]:.6g} {pos[2]:.6g}" '
        f'size="{half[0]:.6g} {half[1]:.6g} {half[2]:.6g}" rgba="{rgba}" {extra}/>'
    )


VISUAL = 'contype="0" conaffinity="0" mass="0"'
"""Attributes of a geom that is only seen (a screen, a label), never touched."""


def eased_time(waypoints: list[Waypoint], t: float) -> float:
    """``t`` remapped so the path starts and stops smoothly at every waypoint (smoothstep in time).

    Linear interpolation jumps the velocity at each waypoint; a held object feels that as a jolt
    (a thin phone slips out of the fingers). Easing each segment keeps the waypoints and their times.
    """
    for a, b in zip(waypoints, waypoints[1:], strict=False):
        if a.t <= t < b.t:
            f = (t - a.t) / (b.t - a.t)
            return a.t + (3 * f**2 - 2 * f**3) * (b.t - a.t)
    return t


class StandInTask(Task):
    """Scene recipe, robot vectors, contact helpers and expert planning of the RLBench stand-ins.

    A task sets ``task_id``, ``episode_len``, ``reward_stages`` (and ``cameras`` /
    ``default_cameras`` when not front + wrist) and implements :meth:`_objects_xml`,
    :meth:`_lookup`, :meth:`sample_layout`, :meth:`_place`, :meth:`reward` and
    :meth:`expert_waypoints`. The random initial state is ``_place(sample_layout(rng))``.
    """

    cameras = {"front": "front", "wrist": "wrist"}
    default_cameras = ("front", "wrist")
    action_dim = arm_lib.ACTION_DIM
    state_dim = arm_lib.STATE_DIM
    fps = 50
    max_reward = 4
    front_camera: tuple[tuple[float, float, float], tuple[float, float, float], float] = (
        FRONT_CAMERA, FRONT_TARGET, 45.0
    )
    """Position, look-at point (m) and fovy (degrees) of the ``front`` camera."""

    def __init__(self) -> None:
        super().__init__()
        self.arm = arm_lib.Arm(self.model)
        self._lookup()

    # -- task hooks -------------------------------------------------------------------------------
    @abc.abstractmethod
    def _objects_xml(self) -> str:
        """MJCF bodies of the task's objects (inside ``<worldbody>``)."""

    @abc.abstractmethod
    def _lookup(self) -> None:
        """Look up the ids of the task's bodies, geoms and joints in ``self.model``."""

    @abc.abstractmethod
    def sample_layout(self, rng: np.random.Generator) -> Any:
        """The initial placement drawn from ``rng`` (the only randomness of a reset)."""

    @abc.abstractmethod
    def _place(self, layout: Any) -> None:
        """Write ``layout`` into ``self.data`` (and the model's colours, where a task draws them)."""

    @abc.abstractmethod
    def expert_waypoints(self, layout: Any) -> list[Waypoint]:
        """The expert's ``ee`` path for ``layout``; orientations in the radial frame (identity =
        level, pointing away from the base at the waypoint's own position)."""

    # -- scene ------------------------------------------------------------------------------------
    def _scene_xml(self) -> str:
        pos, target, fovy = self.front_camera
        front = arm_lib.lookat_xyaxes(pos, target)
        cams = [f'<camera name="front" pos="{" ".join(map(str, pos))}" xyaxes="{front}" fovy="{fovy}"/>']
        if "top" in self.cameras.values():
            top = arm_lib.lookat_xyaxes(TOP_CAMERA, (TOP_CAMERA[0], TOP_CAMERA[1], 0.0), up=(1, 0, 0))
            top_pos = " ".join(map(str, TOP_CAMERA))
            cams.append(f'<camera name="top" pos="{top_pos}" xyaxes="{top}" fovy="45"/>')
        # Elliptic cones, a high impratio and no-slip iterations: held objects do not creep (module doc).
        return arm_lib.tabletop_scene(
            self.task_id,
            "\n    ".join(cams),
            self._objects_xml(),
            option='cone="elliptic" impratio="10" noslip_iterations="4"',
            back_wall=True,
        )

    def _build(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        return arm_lib.compile_scene(self._scene_xml())

    def _initialize(self, rng: np.random.Generator) -> None:
        self.arm.set_qpos(self.data, arm_lib.HOME_QPOS)
        self._place(self.sample_layout(rng))

    # -- robot ------------------------------------------------------------------------------------
    def get_qpos(self) -> np.ndarray:
        return self.arm.get_qpos(self.data)

    def get_qvel(self) -> np.ndarray:
        return self.arm.get_qvel(self.data)

    def _apply_action(self, action: np.ndarray) -> None:
        self.arm.apply_action(self.data, action)

    # -- state helpers ----------------------------------------------------------------------------
    def set_free_pose(self, joint: str, pos: np.ndarray, quat: np.ndarray) -> None:
        """Put the free ``joint``'s body at ``pos`` (3,) with orientation ``quat`` (4,) wxyz, at rest.

        For resets and crafted states (tests); run ``mujoco.mj_forward`` or ``step`` afterwards.
        """
        j = self.model.joint(joint)
        quat = np.asarray(quat, float) / np.linalg.norm(quat)
        self.data.qpos[j.qposadr[0] : j.qposadr[0] + 7] = [*pos, *quat]
        self.data.qvel[j.dofadr[0] : j.dofadr[0] + 6] = 0.0

    def ee(self) -> np.ndarray:
        """World position (3,) of the gripper's ``ee`` site."""
        return self.data.site_xpos[self.arm.ee_site].copy()

    def finger_touch(self, geoms: Collection[int]) -> tuple[bool, bool]:
        """Whether the left / right finger touches any of ``geoms`` now."""
        n = self.data.ncon
        if n == 0:
            return False, False
        pairs = self.data.contact.geom[:n]
        other = np.isin(pairs, np.fromiter(geoms, int))
        out = []
        for finger in self.arm.finger_geoms:
            hit = ((pairs[:, 0] == finger) & other[:, 1]) | ((pairs[:, 1] == finger) & other[:, 0])
            out.append(bool(hit.any()))
        return out[0], out[1]

    def grasped(self, geoms: Collection[int]) -> bool:
        """Both fingers touch ``geoms``."""
        return all(self.finger_touch(geoms))

    def body_speed(self, body: int) -> float:
        """Linear speed (m/s) of ``body``'s origin."""
        vel = np.empty(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
        return float(np.linalg.norm(vel[3:]))

    def body_geoms(self, body: str) -> set[int]:
        """Ids of the geoms of ``body`` (one body, not its children)."""
        b = self.model.body(body).id
        return {int(g) for g in np.flatnonzero(self.model.geom_bodyid == b)}

    # -- expert -----------------------------------------------------------------------------------
    def expert_actions(self, seed: int) -> np.ndarray:
        """Joint-space plan (episode_len, 7) for the reset of ``seed``; touches no task state."""
        wps = self.expert_waypoints(self.sample_layout(np.random.default_rng(seed)))
        poses, grip = [], []
        for t in range(self.episode_len):
            xyz, quat, g = interpolate(wps, eased_time(wps, t))
            poses.append((xyz, quat_mul(arm_lib.radial_quat(xyz[:2]), quat)))
            grip.append(g)
        actions, ik_err = self.arm.plan(poses, grip, arm_lib.HOME_QPOS)
        if ik_err > 1e-3:  # a waypoint out of reach: fail loudly rather than record a sloppy demo
            msg = f"{self.task_id} seed {seed}: expert path out of reach (IK error {ik_err:.4f} m)"
            raise RuntimeError(msg)
        return actions

    def home_ee(self) -> np.ndarray:
        """The ``ee`` position (3,) of the reset pose, where every expert path starts."""
        return self.arm.ee_pose(arm_lib.HOME_QPOS)[0]
