"""Take Umbrella Out Of Stand (RLBench stand-in): lift a folded umbrella out of the tube it leans in.

Scene (see :mod:`maeselect.sim.rlbench_tasks` for the table, arm and cameras): a stand, a tube of
16 staves on a base disc, inner radius 1.6 cm, rim 9 cm above the table; in it a folded umbrella
22 cm long: a thin shaft (radius 6 mm), the furled canopy (radius 1.5 cm) and a handle (radius 9 mm)
on top. The umbrella's tip rests on the stand's floor and it leans on the rim, so it is at rest from
the first step; its lean direction is random. Placement, uniform and drawn only from the reset seed:

- stand centre x in U[0.26, 0.34], y in U[-0.12, 0.12] m;
- lean direction (the way the handle leans) in U[-pi, pi); the lean angle follows from the geometry
  (the tip against the tube's wall, the shaft against the opposite rim: about 0.25 rad).

Reward stages (the highest that holds): 1 reached (``ee`` within 3 cm of the handle's middle),
2 grasped (both fingers touch the umbrella), 3 lifted (grasped, its tip at least 2 cm above the
stand's floor), 4 out = success (the tip at least 5 mm above the stand's rim).

Expert: comes down on the handle from above with the gripper level (the fingers straddle it),
closes, lifts the umbrella 14 cm straight up (it swings upright in the fingers while the tip is still
in the tube) and holds it there.

Differences from RLBench's ``take_umbrella_out_of_umbrella_stand``: a primitive umbrella and stand
(RLBench's are meshes) with a straight handle, a narrower stand the umbrella leans in, our 6-DOF arm
and two-finger gripper instead of the Franka Panda, joint-position actions at 50 Hz, and a height test
from simulator state instead of RLBench's grasp-and-proximity-sensor condition.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from maeselect.sim.rlbench_tasks import LEVEL, StandInTask, box_geom, quat_mul, yaw_quat
from maeselect.sim.waypoints import Waypoint

STAND_FLOOR = 0.006
"""Height (m) of the stand's floor (the top of its base disc) above the table."""
RIM = 0.09
"""Height (m) of the stand's rim above the table."""
TUBE_INNER = 0.016
TUBE_WALL = 0.005
STAVES = 16
SHAFT_RADIUS = 0.006
SHAFT_LENGTH = 0.22
"""From the tip's lowest point to the shaft's top (m), in the umbrella's frame (origin at the tip)."""
CANOPY = (0.11, 0.18, 0.015)
"""Furled canopy: capsule from, to (m along the shaft) and radius."""
HANDLE = (0.195, 0.235, 0.009)
"""Handle: capsule from, to (m along the shaft) and radius."""
GRASP_AT = 0.215
"""Where on the shaft (m from the tip) the expert grasps: the handle's middle."""
REACH_DIST = 0.03
LIFT_MARGIN = 0.02
OUT_MARGIN = 0.005


def lean_angle() -> float:
    """Tilt (rad) of the umbrella at rest in the stand: the shaft's tip against the tube's wall on one
    side, the shaft touching the rim's inner edge on the other.

    In the lean plane (u across, z up) the tip's sphere centre is C = (-(r_in - r_s), floor + r_s)
    and the rim edge R = (r_in, rim); the shaft axis through C at tilt theta passes R at distance r_s:
    A cos(theta) - B sin(theta) = r_s with (A, B) = R - C.
    """
    a = 2 * TUBE_INNER - SHAFT_RADIUS
    b = RIM - STAND_FLOOR - SHAFT_RADIUS
    return float(np.arccos(SHAFT_RADIUS / np.hypot(a, b)) - np.arctan2(b, a))


@dataclass
class UmbrellaLayout:
    """Stand centre (2,) in m and the direction (rad) the umbrella's handle leans towards."""

    stand_xy: np.ndarray
    lean_dir: float


class TakeUmbrellaTask(StandInTask):
    """Take Umbrella Out Of Stand: grasp the handle of a leaning umbrella and lift it clear of the rim."""

    task_id = "take_umbrella"
    episode_len = 180
    reward_stages = ("reached", "grasped", "lifted", "out")

    # Aimed higher and wider than the other tasks' so the lifted umbrella stays in view.
    front_camera = ((0.75, 0.0, 0.42), (0.14, 0.0, 0.14), 50.0)
    stand_region = ((0.26, 0.34), (-0.12, 0.12))
    approach_height = 0.07
    """How far (m) above the handle the expert starts its descent."""
    lift = 0.14

    def _objects_xml(self) -> str:
        half_h = (RIM - STAND_FLOOR) / 2
        centre = TUBE_INNER + TUBE_WALL / 2
        half_w = centre * np.tan(np.pi / STAVES) + 0.0005  # a hair wider: no gaps between staves
        staves = []
        for i in range(STAVES):
            a = 2 * np.pi * i / STAVES
            q = yaw_quat(a)
            staves.append(
                box_geom(f"stave{i}", (centre * np.cos(a), centre * np.sin(a), STAND_FLOOR + half_h),
                         (TUBE_WALL / 2, half_w, half_h), "0.25 0.35 0.3 1",
                         f'quat="{q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[3]:.6f}"')
            )
        stand = "\n      ".join(staves)
        r = SHAFT_RADIUS
        return f"""<body name="stand" mocap="true" pos="0.3 0 0">
      <geom name="stand_floor" type="cylinder" size="{TUBE_INNER + TUBE_WALL + 0.01} {STAND_FLOOR / 2}"
            pos="0 0 {STAND_FLOOR / 2}" rgba="0.2 0.28 0.24 1"/>
      {stand}
    </body>
    <body name="umbrella" pos="0.3 0 {STAND_FLOOR}">
      <joint name="umbrella_joint" type="free"/>
      <geom name="umbrella_shaft" type="capsule" fromto="0 0 {r} 0 0 {SHAFT_LENGTH - r}" size="{r}"
            mass="0.03" rgba="0.7 0.7 0.72 1" friction="1 0.01 0.001" condim="4"/>
      <geom name="umbrella_canopy" type="capsule" fromto="0 0 {CANOPY[0]} 0 0 {CANOPY[1]}" size="{CANOPY[2]}"
            mass="0.04" rgba="0.2 0.25 0.6 1" friction="1 0.01 0.001" condim="4"/>
      <geom name="umbrella_handle" type="capsule" fromto="0 0 {HANDLE[0]} 0 0 {HANDLE[1]}" size="{HANDLE[2]}"
            mass="0.03" rgba="0.35 0.2 0.1 1" friction="1 0.01 0.001" condim="4"/>
    </body>"""

    def _lookup(self) -> None:
        m = self.model
        self._umbrella_body = m.body("umbrella").id
        self._umbrella_geoms = self.body_geoms("umbrella")
        self._stand_mocap = m.body_mocapid[m.body("stand").id]

    # -- placement --------------------------------------------------------------------------------
    def sample_layout(self, rng: np.random.Generator) -> UmbrellaLayout:
        (x0, x1), (y0, y1) = self.stand_region
        stand_xy = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        return UmbrellaLayout(stand_xy, float(rng.uniform(-np.pi, np.pi)))

    @staticmethod
    def resting_pose(layout: UmbrellaLayout) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) of the umbrella's frame origin (the tip's lowest point when upright) and
        its orientation (4,) wxyz when it leans at rest in the stand of ``layout``."""
        theta = lean_angle()
        u = np.array([np.cos(layout.lean_dir), np.sin(layout.lean_dir), 0.0])
        # The tip's sphere sits against the wall opposite the lean, on the floor.
        floor_centre = np.array([*layout.stand_xy, STAND_FLOOR + SHAFT_RADIUS])
        tip_centre = floor_centre - u * (TUBE_INNER - SHAFT_RADIUS)
        # Tilt by theta towards u: a rotation about the horizontal axis z x u.
        axis = np.cross([0.0, 0.0, 1.0], u)
        quat = np.array([np.cos(theta / 2), *(np.sin(theta / 2) * axis)])
        up = np.array([np.sin(theta) * u[0], np.sin(theta) * u[1], np.cos(theta)])
        return tip_centre - SHAFT_RADIUS * up, quat

    def _place(self, layout: UmbrellaLayout) -> None:
        self.data.mocap_pos[self._stand_mocap] = [*layout.stand_xy, 0.0]
        pos, quat = self.resting_pose(layout)
        self.set_free_pose("umbrella_joint", pos, quat)

    def set_umbrella_pose(self, pos: np.ndarray, tilt: float = 0.0, tilt_dir: float = 0.0) -> None:
        """Put the umbrella's frame origin at ``pos`` (3,), tilted by ``tilt`` towards ``tilt_dir``, at rest
        (crafted states)."""
        tilt_q = np.array([np.cos(tilt / 2), 0.0, np.sin(tilt / 2), 0.0])
        self.set_free_pose("umbrella_joint", np.asarray(pos, float), quat_mul(yaw_quat(tilt_dir), tilt_q))

    def umbrella_point(self, along: float) -> np.ndarray:
        """World position (3,) of the point ``along`` m up the umbrella's axis from its frame origin."""
        b = self._umbrella_body
        return self.data.xpos[b] + along * self.data.xmat[b].reshape(3, 3)[:, 2]

    def tip_height(self) -> float:
        """Height (m) of the umbrella's lowest point above the table: the lower of its two shaft ends."""
        ends = [self.umbrella_point(SHAFT_RADIUS)[2], self.umbrella_point(SHAFT_LENGTH - SHAFT_RADIUS)[2]]
        return float(min(ends) - SHAFT_RADIUS)

    def stand_rim(self) -> float:
        """Height (m) of the stand's rim above the table."""
        return float(self.data.mocap_pos[self._stand_mocap][2] + RIM)

    # -- reward -----------------------------------------------------------------------------------
    def success(self) -> bool:
        return self.tip_height() >= self.stand_rim() + OUT_MARGIN

    def reward(self) -> int:
        if self.success():
            return 4
        if self.grasped(self._umbrella_geoms):
            floor = self.data.mocap_pos[self._stand_mocap][2] + STAND_FLOOR
            return 3 if self.tip_height() >= floor + LIFT_MARGIN else 2
        return 1 if np.linalg.norm(self.ee() - self.umbrella_point(GRASP_AT)) < REACH_DIST else 0

    # -- expert -----------------------------------------------------------------------------------
    def expert_waypoints(self, layout: UmbrellaLayout) -> list[Waypoint]:
        pos, quat = self.resting_pose(layout)
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, quat)
        grasp = pos + GRASP_AT * mat.reshape(3, 3)[:, 2]
        above = grasp + np.array([0.0, 0.0, self.approach_height])
        lifted = grasp + np.array([0.0, 0.0, self.lift])
        return [
            Waypoint(0, self.home_ee(), LEVEL, 1.0),
            Waypoint(45, above, LEVEL, 1.0),
            Waypoint(70, grasp, LEVEL, 1.0),
            Waypoint(77, grasp, LEVEL, 1.0),
            Waypoint(89, grasp, LEVEL, 0.0),
            Waypoint(140, lifted, LEVEL, 0.0),
        ]
