"""A single 6-DOF arm with a parallel gripper, built from primitive geoms, and its IK machinery.

The arm is our own design (no meshes): a ViperX-like chain ``waist`` (yaw), ``shoulder`` (pitch),
``elbow`` (pitch), ``forearm_roll``, ``wrist_angle`` (pitch), ``wrist_rotate`` (roll), then a palm with
two fingers on slide joints. The three wrist axes meet in one point (a spherical wrist). At zero
joint angles the upper arm stands upright and the forearm and gripper point along the base's +x.
Positive pitch angles tip the next link downward.

Control is by position actuators at every joint; the two fingers follow one normalised gripper
command. The robot-side vectors (action, qpos, qvel) are 7-D: the 6 arm joints in radians, then the
gripper opening normalised to [0 closed, 1 open] (ACT's convention). Gravity compensation on every
link keeps the position servos free of a steady-state sag, so a joint-space plan replays closely.

The ``ee`` site sits between the fingers where a grasped box's centre ends up; the scripted experts
move it along a waypoint path with damped-least-squares IK (:meth:`Arm.solve_ik`, :meth:`Arm.plan`).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

ARM_JOINTS: tuple[str, ...] = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
FINGER_JOINTS: tuple[str, ...] = ("left_finger", "right_finger")
FINGER_OPEN = 0.045
"""Finger travel (m) from closed (inner faces touching) to fully open, per finger."""
FINGER_HALF = (0.025, 0.004, 0.012)
"""Half sizes (m) of a finger plate: along the gripper axis, across (closing direction), vertical."""
SHOULDER_HEIGHT = 0.12
UPPER_ARM = 0.22
FOREARM = 0.22
WRIST_TO_EE = 0.09
"""Distance (m) from the wrist pitch axis to the ``ee`` site along the gripper axis."""
HOME_QPOS = np.array([0.0, -0.4, 1.3, 0.0, -0.9, 0.0, 1.0])
"""Reset pose (7,): gripper level and open, tucked in at about (0.14, 0, 0.15) m, clear of the top view."""

JOINT_RANGES: tuple[tuple[float, float], ...] = (
    (-3.1, 3.1), (-1.9, 1.9), (-2.3, 2.3), (-3.1, 3.1), (-2.2, 2.2), (-3.1, 3.1)
)
"""Limits (rad) of the arm joints, also the ranges of their servo targets."""
ACTION_DIM = 7
STATE_DIM = 7


def lookat_xyaxes(pos: Sequence[float], target: Sequence[float], up: Sequence[float] = (0, 0, 1)) -> str:
    """MJCF ``xyaxes`` string of a camera at ``pos`` looking at ``target`` with ``up`` roughly up.

    MuJoCo cameras look along their local -z with +y up in the image, so x = forward x up.
    """
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    x = np.cross(fwd, np.asarray(up, float))
    if np.linalg.norm(x) < 1e-8:
        raise ValueError(f"camera at {pos} looks along its up vector {up}; give another up")
    x /= np.linalg.norm(x)
    y = np.cross(x, fwd)
    return " ".join(f"{v:.6f}" for v in (*x, *y))


def arm_mjcf(base_pos: Sequence[float] = (0.0, 0.0, 0.0)) -> dict[str, str]:
    """MJCF fragments of the arm: ``default`` (classes), ``body`` (the kinematic tree, placed at
    ``base_pos`` on the table surface), ``actuator``, ``contact`` (exclusions)."""
    fx, fy, fz = FINGER_HALF
    bx, by, bz = base_pos
    lim = {j: f"{lo} {hi}" for j, (lo, hi) in zip(ARM_JOINTS, JOINT_RANGES, strict=True)}
    wrist_cam = lookat_xyaxes((-0.02, 0.0, 0.05), (0.12, 0.0, -0.01))
    default = f"""
    <default class="arm">
      <joint damping="4" armature="0.01" frictionloss="0.02"/>
      <position kp="400" forcerange="-60 60"/>
      <geom type="capsule" rgba="0.22 0.24 0.28 1" friction="1 0.01 0.001" condim="3" density="1000"/>
      <default class="finger">
        <joint type="slide" damping="30" armature="0.001" range="0 {FINGER_OPEN}" limited="true"/>
        <position kp="300" forcerange="-12 12" ctrlrange="0 {FINGER_OPEN}" ctrllimited="true"/>
        <geom type="box" rgba="0.85 0.85 0.85 1" friction="1.5 0.02 0.002" condim="4" density="1000"/>
      </default>
    </default>"""
    body = f"""
    <body name="arm_base" pos="{bx} {by} {bz}" childclass="arm">
      <geom name="base_geom" type="cylinder" size="0.055 0.02" pos="0 0 0.02" rgba="0.15 0.15 0.17 1"/>
      <body name="waist_link" pos="0 0 0.04" gravcomp="1">
        <joint name="waist" axis="0 0 1" range="{lim["waist"]}"/>
        <geom name="waist_geom" type="cylinder" size="0.04 0.04" pos="0 0 0.04"/>
        <body name="upper_arm_link" pos="0 0 {SHOULDER_HEIGHT - 0.04}" gravcomp="1">
          <joint name="shoulder" axis="0 1 0" range="{lim["shoulder"]}"/>
          <geom name="upper_arm_geom" fromto="0 0 0 0 0 {UPPER_ARM}" size="0.022"/>
          <body name="forearm_link" pos="0 0 {UPPER_ARM}" gravcomp="1">
            <joint name="elbow" axis="0 1 0" range="{lim["elbow"]}"/>
            <geom name="forearm_geom" fromto="0 0 0 0.12 0 0" size="0.02"/>
            <body name="forearm_roll_link" pos="0.12 0 0" gravcomp="1">
              <joint name="forearm_roll" axis="1 0 0" range="{lim["forearm_roll"]}"/>
              <geom name="forearm_roll_geom" fromto="0 0 0 {FOREARM - 0.12} 0 0" size="0.018"/>
              <body name="wrist_link" pos="{FOREARM - 0.12} 0 0" gravcomp="1">
                <joint name="wrist_angle" axis="0 1 0" range="{lim["wrist_angle"]}"/>
                <geom name="wrist_geom" fromto="0 0 0 0.03 0 0" size="0.016"/>
                <body name="gripper_link" pos="0.04 0 0" gravcomp="1">
                  <joint name="wrist_rotate" axis="1 0 0" range="{lim["wrist_rotate"]}"/>
                  <geom name="palm_geom" type="box" size="0.01 0.06 0.014" pos="0.01 0 0"/>
                  <site name="ee" pos="{WRIST_TO_EE - 0.04} 0 0" size="0.005" rgba="1 0 1 0"/>
                  <camera name="wrist" pos="-0.02 0 0.05" xyaxes="{wrist_cam}" fovy="75"/>
                  <body name="left_finger_link" pos="{0.02 + fx} 0 0" gravcomp="1" childclass="finger">
                    <joint name="left_finger" axis="0 1 0"/>
                    <geom name="left_finger_geom" size="{fx} {fy} {fz}" pos="0 {fy} 0"/>
                  </body>
                  <body name="right_finger_link" pos="{0.02 + fx} 0 0" gravcomp="1" childclass="finger">
                    <joint name="right_finger" axis="0 -1 0"/>
                    <geom name="right_finger_geom" size="{fx} {fy} {fz}" pos="0 {-fy} 0"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>"""
    actuator = "\n".join(
        f'    <position class="arm" name="{j}_act" joint="{j}" ctrlrange="{lo} {hi}" ctrllimited="true"/>'
        for j, (lo, hi) in zip(ARM_JOINTS, JOINT_RANGES, strict=True)
    )
    fingers = (f'    <position class="finger" name="{j}_act" joint="{j}"/>' for j in FINGER_JOINTS)
    actuator += "\n" + "\n".join(fingers)
    contact = """
    <exclude body1="left_finger_link" body2="right_finger_link"/>
    <exclude body1="arm_base" body2="upper_arm_link"/>"""
    return {"default": default, "body": body, "actuator": actuator, "contact": contact}


class Arm:
    """Reads and writes the arm's 7-D robot vectors in a compiled model and plans joint paths.

    Args:
        model: a compiled model that contains the fragments of :func:`arm_mjcf`.
    """

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        joint = lambda n: model.joint(n)
        self.qadr = np.array([joint(n).qposadr[0] for n in ARM_JOINTS])
        self.dadr = np.array([joint(n).dofadr[0] for n in ARM_JOINTS])
        self.finger_qadr = np.array([joint(n).qposadr[0] for n in FINGER_JOINTS])
        self.finger_dadr = np.array([joint(n).dofadr[0] for n in FINGER_JOINTS])
        self.act = np.array([model.actuator(f"{n}_act").id for n in ARM_JOINTS])
        self.finger_act = np.array([model.actuator(f"{n}_act").id for n in FINGER_JOINTS])
        self.range = np.array([joint(n).range for n in ARM_JOINTS])
        self.ee_site = model.site("ee").id
        self.finger_geoms = (model.geom("left_finger_geom").id, model.geom("right_finger_geom").id)
        self.gripper_bodies = {
            model.body(n).id for n in ("gripper_link", "left_finger_link", "right_finger_link")
        }
        self._scratch = mujoco.MjData(model)

    # -- robot vectors ----------------------------------------------------------------------------
    def get_qpos(self, data: mujoco.MjData) -> np.ndarray:
        """(7,) arm joints (rad) and gripper opening in [0, 1] (mean of the two fingers)."""
        g = data.qpos[self.finger_qadr].mean() / FINGER_OPEN
        return np.append(data.qpos[self.qadr], g)

    def get_qvel(self, data: mujoco.MjData) -> np.ndarray:
        """(7,) arm joint velocities (rad/s) and the gripper's normalised opening rate (1/s)."""
        return np.append(data.qvel[self.dadr], data.qvel[self.finger_dadr].mean() / FINGER_OPEN)

    def set_qpos(self, data: mujoco.MjData, qpos: np.ndarray) -> None:
        """Put the arm at the 7-D ``qpos`` (and hold it there: the servos' targets follow)."""
        qpos = np.asarray(qpos, float)
        data.qpos[self.qadr] = qpos[:6]
        data.qpos[self.finger_qadr] = np.clip(qpos[6], 0.0, 1.0) * FINGER_OPEN
        self.apply_action(data, qpos)

    def apply_action(self, data: mujoco.MjData, action: np.ndarray) -> None:
        """Write the 7-D absolute joint targets into ``data.ctrl`` (the gripper clipped to [0, 1])."""
        data.ctrl[self.act] = action[:6]
        data.ctrl[self.finger_act] = np.clip(action[6], 0.0, 1.0) * FINGER_OPEN

    # -- kinematics -------------------------------------------------------------------------------
    def ee_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics of the 6 arm joints ``q``: ``ee`` position (3,) and quaternion (4,) wxyz."""
        d = self._scratch
        d.qpos[self.qadr] = q[:6]
        mujoco.mj_kinematics(self.model, d)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self.ee_site])
        return d.site_xpos[self.ee_site].copy(), quat

    def solve_ik(
        self,
        pos: np.ndarray,
        quat: np.ndarray,
        q0: np.ndarray,
        iters: int = 100,
        tol: float = 1e-5,
        damping: float = 1e-3,
        rot_weight: float = 0.3,
        max_step: float = 0.2,
    ) -> tuple[np.ndarray, float]:
        """Damped-least-squares IK of the ``ee`` site to ``pos`` (3,) and ``quat`` (4,) from ``q0`` (6,).

        ``rot_weight`` (m/rad) scales orientation error against position error; ``max_step`` (rad)
        caps each iteration's largest joint change. Returns the joint angles (6,) and the final
        position error (m). Runs on a private ``MjData``, so no task state is touched.
        """
        model, d = self.model, self._scratch
        q = np.array(q0[:6], dtype=float)
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        cur, conj, dq_rot, rot_err = np.empty(4), np.empty(4), np.empty(4), np.empty(3)
        err_pos = np.full(3, np.inf)
        for _ in range(iters):
            d.qpos[self.qadr] = q
            mujoco.mj_kinematics(model, d)
            err_pos = pos - d.site_xpos[self.ee_site]
            mujoco.mju_mat2Quat(cur, d.site_xmat[self.ee_site])
            mujoco.mju_negQuat(conj, cur)
            mujoco.mju_mulQuat(dq_rot, quat, conj)
            mujoco.mju_quat2Vel(rot_err, dq_rot, 1.0)  # world-frame rotation vector, current -> target
            err = np.concatenate([err_pos, rot_weight * rot_err])
            if np.linalg.norm(err) < tol:
                break
            mujoco.mj_comPos(model, d)
            mujoco.mj_jacSite(model, d, jacp, jacr, self.ee_site)
            jac = np.vstack([jacp[:, self.dadr], rot_weight * jacr[:, self.dadr]])
            dq = jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(6), err)
            # Small steps keep a far jump on the linearisation's good side (no flips, no limits hit).
            dq *= min(1.0, max_step / max(float(np.abs(dq).max()), 1e-12))
            q = np.clip(q + dq, self.range[:, 0], self.range[:, 1])
        return q, float(np.linalg.norm(err_pos))

    def plan(
        self, poses: Sequence[tuple[np.ndarray, np.ndarray]], gripper: Sequence[float], q_start: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """Joint-space plan along an ``ee`` path: one IK solve per step, warm-started from the last.

        Args:
            poses: L targets (position (3,), quaternion (4,) wxyz) of the ``ee`` site.
            gripper: L gripper openings in [0, 1].
            q_start: (6,) or (7,) arm joints the path starts from.

        Returns:
            actions (L, 7) and the largest IK position error along the path (m).
        """
        q = np.asarray(q_start[:6], float)
        out = np.empty((len(poses), ACTION_DIM))
        worst = 0.0
        for t, ((pos, quat), g) in enumerate(zip(poses, gripper, strict=True)):
            q, err = self.solve_ik(pos, quat, q)
            worst = max(worst, err)
            out[t, :6], out[t, 6] = q, g
        return out, worst


def radial_quat(xy: Sequence[float], pitch: float = 0.0) -> np.ndarray:
    """Gripper orientation (4,) wxyz pointing away from the base towards ``xy``, tipped down by ``pitch``.

    This is the orientation the arm reaches with both roll joints at zero, so IK along such a path
    never needs the wrist's singular roll-pitch-roll combinations.
    """
    yaw = float(np.arctan2(xy[1], xy[0]))
    qz = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    qy = np.array([np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0])
    out = np.empty(4)
    mujoco.mju_mulQuat(out, qz, qy)
    return out


SUN_DIR = "-0.2 -0.2 -1"
"""Direction of the scene's directional light (MJCF ``dir``): from above, slightly from the left front."""


def tabletop_scene(
    model: str, cameras: str, objects: str, option: str = "", back_wall: bool = False, sun_dir: str = SUN_DIR
) -> str:
    """The whole MJCF of a single-arm tabletop scene: lights, floor, backdrop walls, table, the arm
    (:func:`arm_mjcf`), then the task's ``cameras`` and ``objects`` (MJCF fragments).

    ``option`` adds attributes to ``<option>``; ``back_wall`` adds the wall behind the arm base.
    Walls around the table give the side, front and wrist views a background instead of black.
    ``sun_dir`` turns the directional light: straight down (``"0 0 -1"``) lights the two faces of a
    wall along x alike, which cameras on both sides of it need to be equally bright.
    """
    parts = arm_mjcf()
    backdrop = 'rgba="0.55 0.57 0.6 1" contype="0" conaffinity="0"'
    back = f'<geom name="backdrop_back" type="box" pos="-0.45 0 0.3" size="0.01 0.9 0.6" {backdrop}/>'
    return f"""
<mujoco model="{model}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" {option}/>
  <visual>
    <global offwidth="640" offheight="640"/>
    <quality shadowsize="0" offsamples="0"/>
    <!-- A near plane of a few mm keeps the palm, 2-4 cm from the wrist camera, from being clipped. -->
    <map znear="0.002" zfar="5"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>
  <default>{parts["default"]}
  </default>
  <worldbody>
    <light name="sun" directional="true" pos="0.3 0.3 2" dir="{sun_dir}" diffuse="0.5 0.5 0.5"
           castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" rgba="0.3 0.3 0.32 1"/>
    <geom name="backdrop_right" type="box" pos="0.25 -0.7 0.3" size="0.9 0.01 0.6" {backdrop}/>
    <geom name="backdrop_far" type="box" pos="0.9 0 0.3" size="0.01 0.9 0.6" {backdrop}/>
    <geom name="backdrop_left" type="box" pos="0.25 0.9 0.3" size="0.9 0.01 0.6" {backdrop}/>
    {back if back_wall else ""}
    <geom name="table" type="box" pos="0.25 0 -0.02" size="0.5 0.6 0.02" rgba="0.42 0.45 0.5 1"/>
    {cameras}
    {parts["body"]}
    {objects}
  </worldbody>
  <actuator>
{parts["actuator"]}
  </actuator>
  <contact>{parts["contact"]}
  </contact>
</mujoco>"""


def compile_scene(xml: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Model and data of an MJCF string (the single-arm tasks' ``Task._build``)."""
    model = mujoco.MjModel.from_xml_string(xml)
    return model, mujoco.MjData(model)
