"""The view-choice suite: box tasks where which camera sees what the next move needs changes per episode.

Not the paper's tasks. On the paper's camera pairs one fixed camera sees the box and the goal in
93-100% of the expert's steps (``bench/view_visibility.py``), so choosing a camera has no room. Here
a wall (the *divider*) stands on the table along the arm's reach axis (y = 0), and the hidden thing
of each task (the box, or the goal bin) is put on a random side of it each episode. The candidate
cameras stand on an arc beyond the table, half on each side of the divider, so each sees what lies
on its own side only: a fixed camera sees the hidden thing in about half of the episodes, and the
camera on the right side of the wall, chosen per episode, sees it nearly always.

- ``peek_pick`` (the suite's tuning task, 4 cameras): the box is behind the divider on a random
  side; the bin, in front of the divider, is seen by every camera. The camera matters until the
  grasp, then no longer.
- ``peek_bin`` (judged, 4 cameras): the box is in front, seen by every camera; the bin is behind the
  divider on a random side. The camera matters for the carry.
- ``peek_two_bins`` (judged, 8 cameras): as ``peek_bin``, with a second, decoy bin of another colour
  on the other side. Only the green bin counts, so a camera that sees one bin must also see which.

World frame, arm, box, bins, reward stages (reached, grasped, lifted, placed) and expert as in
:mod:`maeselect.sim.box_tasks` (:class:`~maeselect.sim.box_tasks.BoxTask`); the expert lifts the box
above the divider before it carries it anywhere.

Cameras: fovy 45, at :data:`ARC_RADIUS` from the workspace centre :data:`ARC_CENTRE` and
:data:`ARC_HEIGHT` above the table, each looking at the centre, named by side and azimuth from +x
(``left30`` at +30 degrees, ``right30`` at -30). Equal distance and field of view give every camera
the same object scale; the directional light points straight down and the backdrop behind the arm
is on, so the two faces of the divider and every camera's background are lit alike. The wrist
camera of the arm is not a candidate (another distance, another scale). ``default_cameras`` is every
candidate, so a collection records all of them.

Placement (uniform, from the reset seed only): a side s in {+1 left, -1 right}; the hidden object at
distance U(:attr:`PeekTask.hidden_r`) from the base and angle s * U(:attr:`PeekTask.hidden_angle`)
from the reach axis; the visible one at x in
:attr:`PeekTask.front_x`, y in :attr:`PeekTask.front_y`; yaws facing the base (the box with
U[-0.1, 0.1] rad more).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from maeselect.sim import arm as arm_lib
from maeselect.sim.box_tasks import LEVEL, WALL, BoxInBinTask, Layout
from maeselect.sim.waypoints import Waypoint

ARC_CENTRE = (0.33, 0.0)
"""Workspace centre (m) the cameras stand around and look at (at :data:`ARC_LOOK_Z`)."""
ARC_RADIUS = 0.55
ARC_HEIGHT = 0.28
ARC_LOOK_Z = 0.02
ARC_FOVY = 45
DIVIDER_X = (0.28, 0.80)
"""The divider's extent along x (m): from in front of the hidden region to past the table's end,
so that cameras at small azimuths, looking along it, cannot see round its far end."""
DIVIDER_H = 0.20
DIVIDER_RGBA = "0.55 0.5 0.45 1"
GOAL_RGBA = "0.2 0.65 0.3 1"
DECOY_RGBA = "0.3 0.4 0.85 1"


def camera_name(azimuth: float) -> str:
    """``left<deg>`` for a camera at positive azimuth (the robot's left, +y), ``right<deg>`` otherwise."""
    return f"{'left' if azimuth > 0 else 'right'}{abs(round(azimuth))}"


def arc_camera_xml(azimuth: float) -> str:
    """MJCF of the candidate camera at ``azimuth`` (degrees from +x, positive towards +y)."""
    a = np.deg2rad(azimuth)
    pos = (ARC_CENTRE[0] + ARC_RADIUS * np.cos(a), ARC_CENTRE[1] + ARC_RADIUS * np.sin(a), ARC_HEIGHT)
    xyaxes = arm_lib.lookat_xyaxes(pos, (*ARC_CENTRE, ARC_LOOK_Z))
    p = " ".join(f"{v:.4f}" for v in pos)
    return f'<camera name="{camera_name(azimuth)}" pos="{p}" xyaxes="{xyaxes}" fovy="{ARC_FOVY}"/>'


class PeekTask(BoxInBinTask):
    """Shared scene, placement and expert of the suite: a bin task with a divider and an arc of cameras.

    A task sets ``task_id``, :attr:`azimuths`, :attr:`role` and :attr:`hidden` (which object goes
    behind the divider); the placement ranges and the expert's timing are shared.
    """

    azimuths: tuple[float, ...]
    """Candidate cameras' azimuths (degrees), half on each side of the divider."""
    role: str
    """``tune`` (the suite's task to tune on) or ``judge`` (a task to judge on)."""
    hidden: str
    """``box`` (the box is put behind the divider) or ``bin`` (the goal bin is)."""
    back_wall = True
    sun_dir = "0 0 -1"
    episode_len = 200

    hidden_r = (0.38, 0.50)
    """Distance (m) of the hidden object from the arm's base."""
    hidden_angle = (14.0, 32.0)
    """Angle (degrees) of the hidden object from the reach axis, on its side; a sector, not a
    rectangle, so the region is wide where the arm can still reach."""
    front_x = (0.19, 0.23)
    front_y = (-0.02, 0.02)
    inner = 0.08
    """Bin inner side (m): a 4 cm box dropped a few cm off the centre lands on a wall, so a drop at
    the middle of the hidden region, blind, misses most bins."""
    container_half_outer = (inner / 2 + WALL, inner / 2 + WALL)
    container_rgba = GOAL_RGBA
    carry_z, drop_z = 0.13, 0.10
    """Carry height (box bottom 0.11 m above the table, over the bins' 0.07 m walls) and release height."""
    via_xy = (0.22, 0.13)
    """Where the expert passes in front of the divider's near end, on the hidden side (y times the side)."""
    route = (18, 18, 15, 5, 10, 18, 18, 20, 12, 4, 8, 15)
    """Steps of the expert's moves: to the via point, above the box, down, still, closing, up, to the
    via point, above the bin, down, still, opening, up. The first via point is skipped where the box
    is in front (its steps then go to the reach above the box)."""

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "azimuths" in cls.__dict__:
            cls.cameras = {camera_name(a): camera_name(a) for a in cls.azimuths}
            cls.default_cameras = tuple(cls.cameras)

    def _cameras_xml(self) -> str:
        return "\n    ".join(arc_camera_xml(a) for a in self.azimuths)

    def _static_geoms(self) -> list[str]:
        (x0, x1), h = DIVIDER_X, DIVIDER_H
        return [
            f'<geom name="divider" type="box" pos="{(x0 + x1) / 2} 0 {h / 2}" '
            f'size="{(x1 - x0) / 2} {WALL / 2} {h / 2}" rgba="{DIVIDER_RGBA}"/>'
        ]

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        side = 1.0 if rng.uniform() < 0.5 else -1.0
        hidden = self.hidden_point(side, rng.uniform(*self.hidden_r), rng.uniform(*self.hidden_angle))
        front = np.array([rng.uniform(*self.front_x), rng.uniform(*self.front_y)])
        box_xy, bin_xy = (hidden, front) if self.hidden == "box" else (front, hidden)
        box_yaw = float(np.arctan2(box_xy[1], box_xy[0]) + rng.uniform(-1, 1) * self.box_yaw_noise)
        return Layout(box_xy, box_yaw, bin_xy, float(np.arctan2(bin_xy[1], bin_xy[0])))

    @staticmethod
    def hidden_point(side: float, r: float, angle: float) -> np.ndarray:
        """The point (2,) at distance ``r`` (m) from the base and ``angle`` (degrees) from the reach
        axis, on ``side`` (+1 left, -1 right)."""
        a = np.deg2rad(angle)
        return np.array([r * np.cos(a), side * r * np.sin(a)])

    def hidden_side(self) -> str:
        """``left`` or ``right``: the side of the divider the hidden object is on now."""
        body = self._box_body if self.hidden == "box" else self.model.body("container").id
        return "left" if self.data.xpos[body][1] > 0 else "right"

    def guessed_layout(self, layout: Layout) -> Layout:
        """``layout`` with the hidden object moved to the middle of its side's region: what a camera
        that does not see it can know (its side, from its absence on the camera's own side)."""
        hidden = layout.box_xy if self.hidden == "box" else layout.container_xy
        middle = self.hidden_point(np.sign(hidden[1]), np.mean(self.hidden_r), np.mean(self.hidden_angle))
        guess = copy.copy(layout)
        if self.hidden == "box":
            guess.box_xy = middle
        else:
            guess.container_xy = middle
        return guess

    def blind_actions(self, seed: int) -> np.ndarray:
        """The expert's joint plan (episode_len, 7) for the reset of ``seed`` as a camera that does not
        see the hidden object would make it: for :meth:`guessed_layout`. Replayed in the true scene it
        measures what a fixed camera gets in the episodes it is on the wrong side for."""
        layout = self.guessed_layout(self.sample_layout(np.random.default_rng(seed)))
        return self._plan(self.expert_waypoints(layout), seed)

    def expert_waypoints(self, layout: Layout) -> list[Waypoint]:
        """The expert's ``ee`` path for ``layout``: round the divider's near end on the hidden side,
        never over the divider, so that the box stays low in every camera's frame."""
        home, _ = self.arm.ee_pose(arm_lib.HOME_QPOS)
        hidden_y = layout.box_xy[1] if self.hidden == "box" else layout.container_xy[1]
        via = np.array([self.via_xy[0], np.sign(hidden_y) * self.via_xy[1], self.carry_z])
        box_above = np.array([*layout.box_xy, self.carry_z])
        grasp = np.array([*layout.box_xy, self.grasp_z])
        bin_above = np.array([*layout.container_xy, self.carry_z])
        drop = np.array([*layout.container_xy, self.drop_z])
        targets = [
            (via, 1.0),
            (box_above, 1.0),
            (grasp, 1.0),
            (grasp, 1.0),
            (grasp, 0.0),
            (box_above, 0.0),
            (via, 0.0),
            (bin_above, 0.0),
            (drop, 0.0),
            (drop, 0.0),
            (drop, 1.0),
            (bin_above, 1.0),
        ]
        steps = list(self.route)
        if self.hidden != "box":  # the box is in front: straight above it
            steps[1] += steps[0]
            del targets[0], steps[0]
        out, t = [Waypoint(0, home, LEVEL, 1.0)], 0
        for (xyz, gripper), dt in zip(targets, steps, strict=True):
            t += dt
            out.append(Waypoint(t, xyz, LEVEL, gripper))
        return out


class PeekPickTask(PeekTask):
    """The box behind the divider on a random side, the bin in front of it (the suite's tuning task).

    Every camera sees the bin; only the cameras on the box's side see the box, so a camera fixed on
    one side must reach for a box it cannot see in half of the episodes.
    """

    task_id = "peek_pick"
    role = "tune"
    hidden = "box"
    azimuths = (75.0, 30.0, -30.0, -75.0)
    hidden_r = (0.38, 0.48)
    hidden_angle = (13.0, 35.0)
    front_x = (0.17, 0.20)
    """Nearer the base than the other tasks' box: the forearm, low over a grasp behind the divider,
    clears the bin's far wall."""


class PeekBinTask(PeekTask):
    """The box in front of the divider, the bin behind it on a random side (judged)."""

    task_id = "peek_bin"
    role = "judge"
    hidden = "bin"
    azimuths = (75.0, 30.0, -30.0, -75.0)


@dataclass
class TwoBinsLayout(Layout):
    """A :class:`~maeselect.sim.box_tasks.Layout` with the decoy bin's floor centre (2,) in m."""

    decoy_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))


class PeekTwoBinsTask(PeekTask):
    """``peek_bin`` with a blue decoy bin on the other side of the divider; only the green bin counts
    (judged, 8 cameras). The decoy is drawn from the hidden region on the other side, on its own:
    a camera that sees only the decoy knows the goal's side, not its place."""

    task_id = "peek_two_bins"
    role = "judge"
    hidden = "bin"
    azimuths = (95.0, 70.0, 45.0, 20.0, -20.0, -45.0, -70.0, -95.0)

    def __init__(self) -> None:
        super().__init__()
        self._decoy_mocap = self.model.body_mocapid[self.model.body("decoy").id]

    def _static_geoms(self) -> list[str]:
        s, h, t = self.inner / 2, self.wall_h, WALL
        walls = [
            ("far", (s + t / 2, 0, h / 2), (t / 2, s + t, h / 2)),
            ("near", (-s - t / 2, 0, h / 2), (t / 2, s + t, h / 2)),
            ("left", (0, s + t / 2, h / 2), (s, t / 2, h / 2)),
            ("right", (0, -s - t / 2, h / 2), (s, t / 2, h / 2)),
        ]
        geoms = "\n      ".join(
            f'<geom name="decoy_{n}" type="box" pos="{p[0]} {p[1]} {p[2]}" size="{z[0]} {z[1]} {z[2]}" '
            f'rgba="{DECOY_RGBA}"/>'
            for n, p, z in walls
        )
        decoy = f'<body name="decoy" mocap="true" pos="0.4 0.15 0">\n      {geoms}\n    </body>'
        return [*super()._static_geoms(), decoy]

    def sample_layout(self, rng: np.random.Generator) -> TwoBinsLayout:
        layout = super().sample_layout(rng)
        # Drawn on its own, so that where the decoy stands tells nothing of where the goal does.
        side = -np.sign(layout.container_xy[1])
        decoy = self.hidden_point(side, rng.uniform(*self.hidden_r), rng.uniform(*self.hidden_angle))
        return TwoBinsLayout(**vars(layout), decoy_xy=decoy)

    def _place(self, layout: TwoBinsLayout) -> None:
        super()._place(layout)
        x, y = layout.decoy_xy
        self.data.mocap_pos[self._decoy_mocap] = [x, y, 0.0]
        yaw = float(np.arctan2(y, x))
        self.data.mocap_quat[self._decoy_mocap] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]


SUITE = ("peek_pick", "peek_bin", "peek_two_bins")
"""The suite's task ids, the tuning task first."""
