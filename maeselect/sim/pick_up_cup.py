"""Pick Up Cup (RLBench stand-in): lift the red cup from among cups of other colours.

Scene (see :mod:`maeselect.sim.rlbench_tasks` for the table, arm and cameras): three cups, 4.8 cm
wide and 8 cm tall (solid cylinders with a dark inside drawn on top), standing on the table: the
target, always red, and two distractors whose colours are drawn from green, blue, yellow, purple
and orange. Placement, uniform and drawn only from the reset seed:

- target centre x in U[0.22, 0.34], y in U[-0.14, 0.14] m;
- distractor centres x in U[0.17, 0.38], y in U[-0.20, 0.20] m, redrawn while closer than 9 cm to
  another cup or where the open gripper comes down on the target.

Reward stages (the highest that holds): 1 reached (``ee`` within 3 cm of the target's centre),
2 grasped (both fingers touch the target), 3 lifted (grasped, its bottom at least 1 cm above the
table), 4 raised = success (the target's bottom at least 5 cm above the table). A distractor never
counts, however high it is.

Expert: comes down on the target from above with the gripper level (the fingers straddle it below
its rim), closes, lifts it 10 cm and holds it there.

Differences from RLBench's ``pick_up_cup``: primitive cups without handles (RLBench's are meshes), one
fixed target colour (RLBench names the colour in a language instruction that these policies do not
get, so it must be visible: red), three cups instead of RLBench's variations, our 6-DOF arm and
two-finger gripper instead of the Franka Panda, joint-position actions at 50 Hz, and a height test
from simulator state instead of RLBench's grasp-and-proximity-sensor condition.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from maeselect.sim.rlbench_tasks import LEVEL, VISUAL, StandInTask
from maeselect.sim.waypoints import Waypoint

CUP_RADIUS = 0.024
CUP_HALF_HEIGHT = 0.04
TARGET_RGBA = (0.85, 0.1, 0.1, 1.0)
DISTRACTOR_PALETTE = (
    (0.1, 0.65, 0.2, 1.0),
    (0.15, 0.3, 0.85, 1.0),
    (0.9, 0.75, 0.1, 1.0),
    (0.6, 0.2, 0.7, 1.0),
    (0.95, 0.5, 0.1, 1.0),
)
NUM_DISTRACTORS = 2
MIN_GAP = 0.09
"""Least centre distance (m) between cups: the open fingers reach 5.3 cm to the side of the ee."""
REACH_DIST = 0.03
LIFT_MARGIN = 0.01
LIFT_HEIGHT = 0.05
"""Height (m) of the target cup's bottom above the table that counts as picked up."""


@dataclass
class CupLayout:
    """Planar centres (2,) in m of the target and the distractors, and the distractors' colours."""

    target_xy: np.ndarray
    distractors: list[np.ndarray] = field(default_factory=list)
    colours: list[int] = field(default_factory=list)
    """Indices into :data:`DISTRACTOR_PALETTE`, one per distractor."""


def _cup_body(name: str, rgba: tuple[float, ...]) -> str:
    c = " ".join(map(str, rgba))
    h = CUP_HALF_HEIGHT
    return f"""<body name="{name}" pos="0.3 0 {h}">
      <joint name="{name}_joint" type="free"/>
      <geom name="{name}_geom" type="cylinder" size="{CUP_RADIUS} {h}" mass="0.06" rgba="{c}"
            friction="1 0.01 0.001" condim="4"/>
      <geom name="{name}_inside" type="cylinder" size="{CUP_RADIUS - 0.004} 0.0005" pos="0 0 {h}"
            rgba="0.12 0.1 0.1 1" {VISUAL}/>
    </body>"""


class PickUpCupTask(StandInTask):
    """Pick Up Cup: grasp the red cup between two distractor cups and lift it."""

    task_id = "pick_up_cup"
    episode_len = 160
    reward_stages = ("reached", "grasped", "lifted", "raised")

    target_region = ((0.22, 0.34), (-0.14, 0.14))
    distractor_region = ((0.17, 0.38), (-0.20, 0.20))

    above_z = 0.14
    grasp_z = 0.055
    """1.5 cm above the cup's centre: the fingers hold its upper half, the palm clears the table."""
    lift_z = grasp_z + 0.10

    def _objects_xml(self) -> str:
        cups = [_cup_body("cup", TARGET_RGBA)]
        cups += [_cup_body(f"distractor{i}", DISTRACTOR_PALETTE[i]) for i in range(NUM_DISTRACTORS)]
        return "\n    ".join(cups)

    def _lookup(self) -> None:
        m = self.model
        self._cup_body = m.body("cup").id
        self._cup_geoms = {m.geom("cup_geom").id}
        self._distractor_geoms = [m.geom(f"distractor{i}_geom").id for i in range(NUM_DISTRACTORS)]

    # -- placement --------------------------------------------------------------------------------
    def sample_layout(self, rng: np.random.Generator) -> CupLayout:
        (x0, x1), (y0, y1) = self.target_region
        layout = CupLayout(np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)]))
        layout.colours = [int(c) for c in rng.choice(len(DISTRACTOR_PALETTE), NUM_DISTRACTORS, replace=False)]
        (x0, x1), (y0, y1) = self.distractor_region
        for _ in range(1000 * NUM_DISTRACTORS):
            if len(layout.distractors) == NUM_DISTRACTORS:
                break
            xy = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            if self._distractor_ok(xy, layout):
                layout.distractors.append(xy)
        if len(layout.distractors) < NUM_DISTRACTORS:
            raise RuntimeError(f"{self.task_id}: no room for {NUM_DISTRACTORS} distractors; widen the region")
        return layout

    @staticmethod
    def _distractor_ok(xy: np.ndarray, layout: CupLayout) -> bool:
        if min(np.linalg.norm(xy - p) for p in [layout.target_xy, *layout.distractors]) < MIN_GAP:
            return False
        # Keep clear of where the open gripper comes down on the target: the fingers reach 5.3 cm
        # to each side, the palm and wrist up to 15 cm behind it (towards the base).
        radial = layout.target_xy / np.linalg.norm(layout.target_xy)
        rel = xy - layout.target_xy
        along, across = float(rel @ radial), float(abs(rel[0] * radial[1] - rel[1] * radial[0]))
        return not (across < 0.085 and -0.18 < along < 0.08)

    def _place(self, layout: CupLayout) -> None:
        self.set_cup_pose(np.array([*layout.target_xy, CUP_HALF_HEIGHT]))
        for i, (xy, colour) in enumerate(zip(layout.distractors, layout.colours, strict=True)):
            self.set_cup_pose(np.array([*xy, CUP_HALF_HEIGHT]), f"distractor{i}")
            self.model.geom_rgba[self._distractor_geoms[i]] = DISTRACTOR_PALETTE[colour]

    def set_cup_pose(self, pos: np.ndarray, which: str = "cup") -> None:
        """Put the target (``which="cup"``) or ``distractor<i>`` upright with its centre at ``pos`` (3,)."""
        self.set_free_pose(f"{which}_joint", np.asarray(pos, float), np.array([1.0, 0.0, 0.0, 0.0]))

    def cup_bottom(self, which: str = "cup") -> float:
        """Height (m) of the lowest point of a cup's base disc above the table."""
        b = self.model.body(which).id
        axis = self.data.xmat[b].reshape(3, 3)[:, 2]
        # The base disc's lowest point: centre minus half height along the axis, minus the radius
        # times the sine of the tilt.
        tilt_sin = float(np.sqrt(max(0.0, 1.0 - axis[2] ** 2)))
        return float(self.data.xpos[b][2] - CUP_HALF_HEIGHT * abs(axis[2]) - CUP_RADIUS * tilt_sin)

    # -- reward -----------------------------------------------------------------------------------
    def success(self) -> bool:
        return self.cup_bottom() >= LIFT_HEIGHT

    def reward(self) -> int:
        if self.success():
            return 4
        if self.grasped(self._cup_geoms):
            return 3 if self.cup_bottom() >= LIFT_MARGIN else 2
        return 1 if np.linalg.norm(self.ee() - self.data.xpos[self._cup_body]) < REACH_DIST else 0

    # -- expert -----------------------------------------------------------------------------------
    def expert_waypoints(self, layout: CupLayout) -> list[Waypoint]:
        above = np.array([*layout.target_xy, self.above_z])
        grasp = np.array([*layout.target_xy, self.grasp_z])
        lift = np.array([*layout.target_xy, self.lift_z])
        return [
            Waypoint(0, self.home_ee(), LEVEL, 1.0),
            Waypoint(40, above, LEVEL, 1.0),
            Waypoint(65, grasp, LEVEL, 1.0),
            Waypoint(72, grasp, LEVEL, 1.0),
            Waypoint(84, grasp, LEVEL, 0.0),
            Waypoint(120, lift, LEVEL, 0.0),
        ]
