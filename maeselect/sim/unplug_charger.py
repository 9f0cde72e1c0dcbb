"""Unplug Charger (RLBench stand-in): pull a charger out of a wall socket along the socket's axis.

Scene (see :mod:`maeselect.sim.rlbench_tasks` for the table, arm and cameras; this task also has the
``top`` camera, and the paper runs it with top + wrist): a wall, a 2 x 20 x 18 cm panel standing on the
table with its face to the robot, carrying a white socket plate; plugged into it a charger, a
4 x 4.4 x 5 cm box whose two prongs (drawn only) go into the socket.

The charger hangs on a slide joint along the socket's axis (out of the wall, towards the robot),
range 0 (plugged in) to 12 cm, with 3 N of friction loss and some damping: it does not move until
pulled with more than 3 N along the axis, then slides out. This stands in for the prongs' friction
in the socket; a slide joint is deterministic and cannot be jolted off its axis, where a weld that
breaks past a force threshold would need per-step bookkeeping and releases the charger abruptly.
The joint keeps the charger on the axis after it is out too (RLBench's charger comes free).

Placement, uniform and drawn only from the reset seed: the wall's face centre at radial distance
U[0.34, 0.46] m from the arm's base and bearing U[-0.5, 0.5] rad from +x, facing the arm; socket centre
height U[0.04, 0.09] m.

Reward stages (the highest that holds): 1 reached (``ee`` within 3 cm of the grasp point, 2.9 cm in
front of the wall on the socket's axis), 2 grasped (both fingers touch the charger), 3 loosened (it
has moved at least 1 cm out), 4 unplugged = success (at least 4 cm out: the prongs, 1.8 cm long, are
clear of the socket).

Expert: the gripper level at the socket's height, it comes in from 9 cm in front of the socket along
its axis with the fingers straddling the charger, closes, pulls it 7 cm straight back along the axis
and holds.

Differences from RLBench's ``unplug_charger``: a box charger and panel wall (RLBench's are meshes), the
prongs' grip modelled as joint friction, the socket always facing the robot's base (our arm's wrist
cannot point the level gripper off its radial plane without rolling its forearm), our 6-DOF arm and
two-finger gripper instead of the Franka Panda, joint-position actions at 50 Hz, and success from the
slide joint's position instead of RLBench's proximity sensor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maeselect.sim.rlbench_tasks import LEVEL, VISUAL, StandInTask, box_geom, yaw_quat
from maeselect.sim.waypoints import Waypoint

WALL_HALF = (0.01, 0.10, 0.09)
"""Half sizes (m) of the wall panel: thickness (along the socket axis), width, height."""
PLATE_HALF = (0.002, 0.032, 0.032)
CHARGER_HALF = (0.02, 0.022, 0.025)
"""Half sizes (m) of the charger: along the socket axis, across, vertical."""
PRONG_LENGTH = 0.018
SLIDE_RANGE = 0.12
FRICTION_LOSS = 3.0
"""Force (N) the charger resists sliding with, standing in for the prongs' grip in the socket."""
GRASP_DEPTH = 0.029
"""Distance (m) of the grasp point in front of the wall's face: the fingertips, 2 cm beyond it, stop 5 mm
short of the socket plate."""
REACH_DIST = 0.03
LOOSE_DIST = 0.01
UNPLUG_DIST = 0.04
"""How far (m) out along the socket axis counts as unplugged."""


@dataclass
class ChargerLayout:
    """Planar centre (2,) of the wall's face (m), the socket's height (m) and the axis yaw (rad).

    ``yaw`` points from the arm's base to the wall; the charger comes out along -yaw.
    """

    face_xy: np.ndarray
    socket_z: float
    yaw: float


class UnplugChargerTask(StandInTask):
    """Unplug Charger: grasp a charger plugged into a wall socket and pull it out along the axis."""

    task_id = "unplug_charger"
    cameras = {"front": "front", "top": "top", "wrist": "wrist"}
    default_cameras = ("top", "wrist")
    episode_len = 160
    reward_stages = ("reached", "grasped", "loosened", "unplugged")

    distance_range = (0.34, 0.46)
    bearing_range = (-0.5, 0.5)
    socket_z_range = (0.04, 0.09)

    approach = 0.09
    """Distance (m) in front of the grasp point where the expert lines up with the socket axis."""
    pull = 0.07

    def _objects_xml(self) -> str:
        wx, wy, wz = WALL_HALF
        px, py, pz = PLATE_HALF
        cx, cy, cz = CHARGER_HALF
        # Wall frame: origin on the table under the wall's face, +x into the wall, socket at z = 0 of
        # the socket body (placed at the socket height on reset).
        prongs = [
            box_geom(f"charger_prong{i}", (cx + PRONG_LENGTH / 2, s * 0.008, 0.0),
                     (PRONG_LENGTH / 2, 0.0015, 0.004), "0.8 0.7 0.3 1", VISUAL)
            for i, s in enumerate((-1, 1))
        ]
        return f"""<body name="wall" mocap="true" pos="0.4 0 0">
      {box_geom("wall_panel", (wx, 0, wz), WALL_HALF, "0.7 0.68 0.62 1")}
    </body>
    <body name="socket" mocap="true" pos="0.4 0 0.06">
      {box_geom("socket_plate", (-px, 0, 0), PLATE_HALF, "0.95 0.95 0.95 1")}
      <body name="charger" pos="{-2 * px - cx - 0.001} 0 0">
        <joint name="charger_slide" type="slide" axis="-1 0 0" range="0 {SLIDE_RANGE}" limited="true"
               frictionloss="{FRICTION_LOSS}" damping="3" armature="0.01"/>
        <geom name="charger_geom" type="box" size="{cx} {cy} {cz}" mass="0.08" rgba="0.12 0.12 0.14 1"
              friction="1 0.01 0.001" condim="4"/>
        {box_geom("charger_label", (-cx, 0, 0.006), (0.0005, cy - 0.008, 0.006), "0.3 0.8 0.4 1", VISUAL)}
        {prongs[0]}
        {prongs[1]}
      </body>
    </body>"""

    def _lookup(self) -> None:
        m = self.model
        self._wall_mocap = m.body_mocapid[m.body("wall").id]
        self._socket_mocap = m.body_mocapid[m.body("socket").id]
        self._charger_body = m.body("charger").id
        self._charger_geoms = {m.geom("charger_geom").id}
        joint = m.joint("charger_slide")
        self._slide_qadr, self._slide_dadr = joint.qposadr[0], joint.dofadr[0]

    # -- placement --------------------------------------------------------------------------------
    def sample_layout(self, rng: np.random.Generator) -> ChargerLayout:
        dist = rng.uniform(*self.distance_range)
        yaw = rng.uniform(*self.bearing_range)
        face_xy = dist * np.array([np.cos(yaw), np.sin(yaw)])
        return ChargerLayout(face_xy, float(rng.uniform(*self.socket_z_range)), float(yaw))

    def _place(self, layout: ChargerLayout) -> None:
        q = yaw_quat(layout.yaw)
        self.data.mocap_pos[self._wall_mocap] = [*layout.face_xy, 0.0]
        self.data.mocap_quat[self._wall_mocap] = q
        self.data.mocap_pos[self._socket_mocap] = [*layout.face_xy, layout.socket_z]
        self.data.mocap_quat[self._socket_mocap] = q
        self.set_pulled_out(0.0)

    def set_pulled_out(self, distance: float) -> None:
        """Put the charger ``distance`` m out of the socket along its axis, at rest (crafted states)."""
        self.data.qpos[self._slide_qadr] = distance
        self.data.qvel[self._slide_dadr] = 0.0

    def pulled_out(self) -> float:
        """How far (m) the charger is out of the socket along the socket's axis."""
        return float(self.data.qpos[self._slide_qadr])

    def grasp_point(self) -> np.ndarray:
        """World position (3,) where the expert holds the plugged-in charger."""
        axis = self._axis()
        return self.data.mocap_pos[self._socket_mocap] - axis * GRASP_DEPTH

    def _axis(self) -> np.ndarray:
        q = self.data.mocap_quat[self._socket_mocap]
        yaw = 2 * np.arctan2(q[3], q[0])
        return np.array([np.cos(yaw), np.sin(yaw), 0.0])

    # -- reward -----------------------------------------------------------------------------------
    def success(self) -> bool:
        return self.pulled_out() >= UNPLUG_DIST

    def reward(self) -> int:
        out = self.pulled_out()
        if out >= UNPLUG_DIST:
            return 4
        if out >= LOOSE_DIST:
            return 3
        if self.grasped(self._charger_geoms):
            return 2
        target = self.grasp_point() - self._axis() * out
        return 1 if np.linalg.norm(self.ee() - target) < REACH_DIST else 0

    # -- expert -----------------------------------------------------------------------------------
    def expert_waypoints(self, layout: ChargerLayout) -> list[Waypoint]:
        axis = np.array([np.cos(layout.yaw), np.sin(layout.yaw), 0.0])
        grasp = np.array([*layout.face_xy, layout.socket_z]) - axis * GRASP_DEPTH
        ready = grasp - axis * self.approach
        pulled = grasp - axis * self.pull
        return [
            Waypoint(0, self.home_ee(), LEVEL, 1.0),
            Waypoint(40, ready, LEVEL, 1.0),
            Waypoint(70, grasp, LEVEL, 1.0),
            Waypoint(77, grasp, LEVEL, 1.0),
            Waypoint(89, grasp, LEVEL, 0.0),
            Waypoint(135, pulled, LEVEL, 0.0),
        ]
