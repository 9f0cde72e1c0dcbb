"""Phone On Base (RLBench stand-in): pick up a flat phone and put it into the recess of its base.

Scene (see :mod:`maeselect.sim.rlbench_tasks` for the table, arm and cameras): a phone, a
8 x 4 x 1.4 cm dark box with a blue screen on top, lying flat on the robot's left; a base, a
10.6 x 6.6 cm slab 1 cm high on the robot's right, with a rim 8 mm wide and 6 mm high around a recess
1 cm longer and wider than the phone. Placement, uniform and drawn only from the reset seed:

- phone centre x in U[0.22, 0.32], y in U[0.06, 0.16] m; its long axis pointing away from the
  arm (yaw = atan2(y, x)) plus U[-0.4, 0.4] rad;
- base centre x in U[0.24, 0.34], y in U[-0.18, -0.08] m; yaw likewise.

Reward stages (the highest that holds): 1 reached (``ee`` within 3 cm of the phone's centre), 2
grasped (both fingers touch the phone), 3 lifted (grasped, the phone's bottom at least 2 cm above the
table), 4 placed = success (the phone lies in the recess: centre within 1.2 cm of the base's centre,
long axes within 0.15 rad (either way round: the phone is symmetric), tilted less than 0.1 rad,
resting on the recess floor, no finger touching it, moving slower than 5 cm/s).

Expert: a top-down grasp (the gripper pitched straight down, its wrist turned so the fingers close
across the phone's width), lift, carry while turning the wrist to the base's yaw, lower the phone
to 4 mm above the rim, open (it drops into the recess) and back off upwards.

Differences from RLBench's ``phone_on_base``: a box phone and a slab base built from primitives (not
RLBench's meshes), a recess instead of the base's cradle, narrower placement ranges, our 6-DOF arm
with a two-finger gripper instead of the Franka Panda, joint-position actions at 50 Hz, and a success
test from simulator state instead of RLBench's proximity sensor.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from maeselect.sim.rlbench_tasks import (
    LEVEL,
    REST_SPEED,
    VISUAL,
    StandInTask,
    box_geom,
    quat_mul,
    radial_yaw,
    wrap,
    yaw_quat,
)
from maeselect.sim.waypoints import Waypoint

PHONE_HALF = (0.04, 0.02, 0.007)
"""Half sizes (m) of the phone: along its long axis, across, thickness."""
BASE_FLOOR = 0.01
"""Height (m) of the recess floor above the table."""
RIM_HEIGHT = 0.006
RIM = 0.008
"""Rim wall thickness (m)."""
CLEARANCE = 0.005
"""Gap (m) between the phone and the rim on every side when centred."""
RECESS_HALF = (PHONE_HALF[0] + CLEARANCE, PHONE_HALF[1] + CLEARANCE)
POS_TOL = 0.012
YAW_TOL = 0.15
TILT_TOL = 0.1
REACH_DIST = 0.03
LIFT_MARGIN = 0.02


def top_down(delta: float) -> np.ndarray:
    """Radial-frame orientation (4,) of a gripper pointing straight down, turned by ``delta`` about z."""
    pitch = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])
    return quat_mul(yaw_quat(delta), pitch)


@dataclass
class PhoneLayout:
    """Planar positions (2,) in m and yaws (rad) of the phone's and the base's long axes."""

    phone_xy: np.ndarray
    phone_yaw: float
    base_xy: np.ndarray
    base_yaw: float


class PhoneOnBaseTask(StandInTask):
    """Phone On Base: a top-down pick of a flat phone, placed into a recess of matching size."""

    task_id = "phone_on_base"
    episode_len = 240
    reward_stages = ("reached", "grasped", "lifted", "placed")

    phone_region = ((0.22, 0.32), (0.06, 0.16))
    base_region = ((0.24, 0.34), (-0.18, -0.08))
    yaw_noise = 0.4

    # Expert: heights (m) of the ee above the table. Pointing down, the fingertips are 2 cm below it.
    above_z = 0.10
    grasp_z = 0.022
    """The fingertips 2 mm above the table, 12 of the phone's 14 mm between the fingers."""
    release_z = grasp_z + BASE_FLOOR + RIM_HEIGHT + 0.004
    """The phone's bottom 4 mm above the rim: it drops into the recess, the fingertips clear the rim."""

    def _objects_xml(self) -> str:
        px, py, pz = PHONE_HALF
        rx, ry = RECESS_HALF
        rim_z = BASE_FLOOR + RIM_HEIGHT / 2
        slab, rim = "0.85 0.85 0.82 1", "0.55 0.55 0.6 1"
        base = [
            box_geom("base_slab", (0, 0, BASE_FLOOR / 2), (rx + RIM, ry + RIM, BASE_FLOOR / 2), slab),
            box_geom("base_rim_far", (rx + RIM / 2, 0, rim_z), (RIM / 2, ry + RIM, RIM_HEIGHT / 2), rim),
            box_geom("base_rim_near", (-rx - RIM / 2, 0, rim_z), (RIM / 2, ry + RIM, RIM_HEIGHT / 2), rim),
            box_geom("base_rim_left", (0, ry + RIM / 2, rim_z), (rx, RIM / 2, RIM_HEIGHT / 2), rim),
            box_geom("base_rim_right", (0, -ry - RIM / 2, rim_z), (rx, RIM / 2, RIM_HEIGHT / 2), rim),
        ]
        base_xml = "\n      ".join(base)
        return f"""<body name="base" mocap="true" pos="0.3 -0.12 0">
      {base_xml}
    </body>
    <body name="phone" pos="0.27 0.1 {pz}">
      <joint name="phone_joint" type="free"/>
      <geom name="phone_geom" type="box" size="{px} {py} {pz}" mass="0.1" rgba="0.08 0.08 0.1 1"
            friction="1 0.01 0.001" condim="4"/>
      {box_geom("phone_screen", (0, 0, pz), (px - 0.004, py - 0.003, 0.0005), "0.2 0.5 0.9 1", VISUAL)}
    </body>"""

    def _lookup(self) -> None:
        m = self.model
        self._phone_body = m.body("phone").id
        self._phone_geoms = {m.geom("phone_geom").id}
        self._base_mocap = m.body_mocapid[m.body("base").id]

    # -- placement --------------------------------------------------------------------------------
    def sample_layout(self, rng: np.random.Generator) -> PhoneLayout:
        (px0, px1), (py0, py1) = self.phone_region
        phone_xy = np.array([rng.uniform(px0, px1), rng.uniform(py0, py1)])
        phone_yaw = radial_yaw(phone_xy) + rng.uniform(-1, 1) * self.yaw_noise
        (bx0, bx1), (by0, by1) = self.base_region
        base_xy = np.array([rng.uniform(bx0, bx1), rng.uniform(by0, by1)])
        base_yaw = radial_yaw(base_xy) + rng.uniform(-1, 1) * self.yaw_noise
        return PhoneLayout(phone_xy, float(phone_yaw), base_xy, float(base_yaw))

    def _place(self, layout: PhoneLayout) -> None:
        self.set_phone_pose(np.array([*layout.phone_xy, PHONE_HALF[2]]), layout.phone_yaw)
        self.data.mocap_pos[self._base_mocap] = [*layout.base_xy, 0.0]
        self.data.mocap_quat[self._base_mocap] = yaw_quat(layout.base_yaw)

    def set_phone_pose(self, pos: np.ndarray, yaw: float = 0.0) -> None:
        """Put the phone's centre at ``pos`` (3,), lying flat with its long axis at ``yaw``, at rest."""
        self.set_free_pose("phone_joint", np.asarray(pos, float), yaw_quat(yaw))

    def base_point(self, local: np.ndarray) -> np.ndarray:
        """World position (3,) of ``local`` (3,) in the base's frame (origin under the recess centre)."""
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, self.data.mocap_quat[self._base_mocap])
        return self.data.mocap_pos[self._base_mocap] + rot.reshape(3, 3) @ np.asarray(local, float)

    def base_yaw(self) -> float:
        """Yaw (rad) of the base's long axis (its mocap orientation is a pure yaw)."""
        q = self.data.mocap_quat[self._base_mocap]
        return float(2 * np.arctan2(q[3], q[0]))

    # -- reward -----------------------------------------------------------------------------------
    def phone_on_base(self) -> bool:
        """The phone lies released and at rest in the recess, aligned within the tolerances."""
        pos = self.data.xpos[self._phone_body]
        mat = self.data.xmat[self._phone_body].reshape(3, 3)
        rest = self.base_point([0.0, 0.0, BASE_FLOOR + PHONE_HALF[2]])
        if np.linalg.norm(pos[:2] - rest[:2]) > POS_TOL or abs(pos[2] - rest[2]) > 0.003:
            return False
        if np.arccos(np.clip(mat[2, 2], -1.0, 1.0)) > TILT_TOL:
            return False
        yaw = float(np.arctan2(mat[1, 0], mat[0, 0]))
        if abs(wrap(yaw - self.base_yaw(), np.pi)) > YAW_TOL:
            return False
        released = not any(self.finger_touch(self._phone_geoms))
        return released and self.body_speed(self._phone_body) < REST_SPEED

    def success(self) -> bool:
        return self.phone_on_base()

    def reward(self) -> int:
        if self.phone_on_base():
            return 4
        phone = self.data.xpos[self._phone_body]
        if self.grasped(self._phone_geoms):
            return 3 if phone[2] - PHONE_HALF[2] >= LIFT_MARGIN else 2
        return 1 if np.linalg.norm(self.ee() - phone) < REACH_DIST else 0

    # -- expert -----------------------------------------------------------------------------------
    def expert_waypoints(self, layout: PhoneLayout) -> list[Waypoint]:
        # Wrist turns in the radial frame; the phone is symmetric, so the base's yaw is matched
        # modulo a half turn, whichever is nearer to the grasp's turn.
        grab = wrap(layout.phone_yaw - radial_yaw(layout.phone_xy), np.pi)
        put = grab + wrap(layout.base_yaw - radial_yaw(layout.base_xy) - grab, np.pi)
        q_grab, q_put = top_down(grab), top_down(put)
        above = np.array([*layout.phone_xy, self.above_z])
        grasp = np.array([*layout.phone_xy, self.grasp_z])
        over = np.array([*layout.base_xy, self.above_z])
        low = np.array([*layout.base_xy, self.release_z])
        return [
            Waypoint(0, self.home_ee(), LEVEL, 1.0),
            # Pitch down first, then turn the wrist: slerps of a pure pitch and a pure roll keep the
            # path where the forearm roll stays at zero (a direct slerp would need it).
            Waypoint(30, above, top_down(0.0), 1.0),
            Waypoint(40, above, q_grab, 1.0),
            Waypoint(65, grasp, q_grab, 1.0),
            Waypoint(73, grasp, q_grab, 1.0),
            Waypoint(85, grasp, q_grab, 0.0),
            Waypoint(110, above, q_grab, 0.0),
            Waypoint(160, over, q_put, 0.0),
            Waypoint(185, low, q_put, 0.0),
            Waypoint(193, low, q_put, 0.0),
            Waypoint(205, low, q_put, 1.0),
            Waypoint(230, over + np.array([0.0, 0.0, 0.02]), q_put, 1.0),
        ]
