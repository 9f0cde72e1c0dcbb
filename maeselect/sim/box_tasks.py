"""The paper's single-arm box tasks: Put Box In Cabinet, Put Box In Bin, Put Box In Bin with Disturbance.

One scene recipe serves all three (:class:`BoxTask`): a table, the 6-DOF arm of
:mod:`maeselect.sim.arm` at the origin reaching along +x, a red 4 cm cube (the target box), a
container and, in the disturbance variant, distractor cubes of other colours. A variant sets the
container's geometry, what counts as inside it, its placement region and how the expert carries
the box there (see :class:`BoxInBinDisturbanceTask` for how small a variant can be).

World frame: the table surface is z = 0, the arm's base is at the origin, +x points away from the
robot, +y to its left. Placement, uniform and drawn only from the reset seed:

- target box centre: x in U[0.22, 0.32], y in U[0.04, 0.16] m, resting on the table, turned to
  face the base (yaw = atan2(y, x)) plus U[-0.1, 0.1] rad;
- container (cabinet or bin) floor centre: see each class; turned so its open side faces the base.

Cameras (public name = scene name), all square, fovy 45 unless noted:

- ``top``: 0.8 m above (0.30, 0) looking straight down, the robot at the bottom of the image;
- ``left``: on the robot's left, 0.13 m above the table at (0.30, 0.58), looking across the table
  (towards -y): it sees heights and the cabinet's inside, but hardly how far away a box on the
  table is;
- ``wrist``: on the gripper, looking forward between the fingers (fovy 75).

Reward stages (per state, the highest that holds): 1 reached (``ee`` within 3 cm of the box centre),
2 grasped (both fingers touch the box), 3 lifted (grasped and the box's bottom at least 2 cm above
the table), 4 placed = success (the box's centre inside the container's inner volume, no finger
touching it, and its speed below 5 cm/s).

The scripted expert comes down on the box from above with the gripper level (the fingers straddle
the box, so it needs no free corridor on the table), closes, lifts, carries the box to the container,
releases it and backs off. Damped-least-squares IK (:meth:`maeselect.sim.arm.Arm.plan`) turns that
end-effector path into joint targets; the joint plan is what ``step`` replays, so the expert is a
pure joint-space plan of the joint-controlled scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from maeselect.sim import arm as arm_lib
from maeselect.sim.base import Task
from maeselect.sim.waypoints import Waypoint, interpolate

BOX_HALF = 0.02
"""Half edge (m) of the target and distractor cubes."""
BOX_RGBA = (0.85, 0.1, 0.1, 1.0)
DISTRACTOR_RGBA = ((0.1, 0.65, 0.2, 1.0), (0.15, 0.3, 0.85, 1.0), (0.9, 0.75, 0.1, 1.0), (0.6, 0.2, 0.7, 1.0))
REACH_DIST = 0.03
LIFT_MARGIN = 0.02
REST_SPEED = 0.05
WALL = 0.01
"""Container wall thickness (m)."""
MIN_GAP = 0.08
"""Least centre distance (m) between cubes: a turned 4 cm cube reaches 2.8 cm from its centre."""
TOP_CAMERA = (0.30, 0.0, 0.8)
LEFT_CAMERA = (0.30, 0.58, 0.13)
LEFT_TARGET = (0.32, -0.10, 0.04)
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
"""Waypoint orientation in the radial frame: gripper level, pointing away from the base."""


@dataclass
class Layout:
    """One initial placement: planar positions (2,) in m and yaws in rad."""

    box_xy: np.ndarray
    box_yaw: float
    container_xy: np.ndarray
    container_yaw: float
    distractors: list[tuple[np.ndarray, float]] = field(default_factory=list)


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _box_geom(name: str, pos: tuple[float, ...], half: tuple[float, ...], rgba: str) -> str:
    return (
        f'<geom name="{name}" type="box" pos="{pos[0]} {pos[1]} {pos[2]}" '
        f'size="{half[0]} {half[1]} {half[2]}" rgba="{rgba}"/>'
    )


def _cube_body(name: str, rgba: tuple[float, ...], xy: tuple[float, float]) -> str:
    h, c = BOX_HALF, " ".join(map(str, rgba))
    return f"""<body name="{name}" pos="{xy[0]} {xy[1]} {h}">
      <joint name="{name}_joint" type="free"/>
      <geom name="{name}_geom" type="box" size="{h} {h} {h}" mass="0.05" rgba="{c}" friction="1 0.01 0.001"
            condim="4"/>
    </body>"""


class BoxTask(Task):
    """Shared scene, placement, reward, success test and expert of the single-arm box tasks.

    A variant sets ``task_id``, :attr:`container_region`, :attr:`container_half_outer` and
    implements :meth:`_container_geoms`, :meth:`_inside` and :meth:`_place_waypoints`;
    :attr:`num_distractors` adds distractor cubes.
    """

    cameras = {"top": "top", "left": "left", "wrist": "wrist"}
    default_cameras = ("top", "left")
    action_dim = arm_lib.ACTION_DIM
    state_dim = arm_lib.STATE_DIM
    fps = 50
    episode_len = 300
    max_reward = 4
    reward_stages = ("reached", "grasped", "lifted", "placed")

    box_region = ((0.22, 0.32), (0.04, 0.16))
    """Target box centre ranges ((x_lo, x_hi), (y_lo, y_hi)) in m."""
    box_yaw_noise = 0.1
    """Half range (rad) of the box's yaw around facing the base."""
    container_region: tuple[tuple[float, float], tuple[float, float]]
    """Container floor-centre ranges ((x_lo, x_hi), (y_lo, y_hi)) in m."""
    container_half_outer: tuple[float, float]
    """Half extents (m) of the container's footprint along its local x and y."""
    container_rgba = "0.75 0.6 0.4 1"
    num_distractors = 0
    distractor_region = ((0.16, 0.38), (-0.06, 0.26))
    """Distractor centre ranges ((x_lo, x_hi), (y_lo, y_hi)) in m, before rejection."""

    # Expert: heights (m) of the ee above the table, and the steps of the grasp phase.
    above_z = 0.10
    grasp_z = BOX_HALF + 0.005
    """Slightly above the box centre, so the palm clears the table."""
    t_above, t_down, t_close, t_closed = 45, 75, 85, 100

    def __init__(self) -> None:
        super().__init__()
        self.arm = arm_lib.Arm(self.model)
        m = self.model
        self._box_body = m.body("box").id
        self._box_geom = m.geom("box_geom").id
        self._box_qadr = m.joint("box_joint").qposadr[0]
        self._box_dadr = m.joint("box_joint").dofadr[0]
        self._container_mocap = m.body_mocapid[m.body("container").id]
        self._distractor_qadr = [
            m.joint(f"distractor{i}_joint").qposadr[0] for i in range(self.num_distractors)
        ]

    # -- variant hooks ----------------------------------------------------------------------------
    def _container_geoms(self) -> list[str]:
        """MJCF geoms of the container in its own frame: origin at the inner floor centre on the
        table, local +x pointing away from the base (its open side faces -x or +z)."""
        raise NotImplementedError

    def _inside(self, local: np.ndarray) -> bool:
        """Whether a box centre at ``local`` (3,) in the container frame is inside its inner volume."""
        raise NotImplementedError

    def _place_waypoints(self, t: int, layout: Layout) -> list[Waypoint]:
        """Waypoints after the box is grasped at step ``t``: lift, carry in, release, back off."""
        raise NotImplementedError

    def _static_geoms(self) -> list[str]:
        """MJCF elements of the world body beside the container and the cubes (screens, shelves, a
        second container); none by default."""
        return []

    # -- scene ------------------------------------------------------------------------------------
    back_wall = False
    """Whether the scene has the backdrop behind the arm's base (cameras that look back need it)."""
    sun_dir = arm_lib.SUN_DIR

    def _cameras_xml(self) -> str:
        """MJCF of the scene's cameras: ``top`` and ``left`` (the module docstring)."""
        top = arm_lib.lookat_xyaxes(TOP_CAMERA, (TOP_CAMERA[0], TOP_CAMERA[1], 0.0), up=(1, 0, 0))
        left = arm_lib.lookat_xyaxes(LEFT_CAMERA, LEFT_TARGET)
        return (
            f'<camera name="top" pos="{" ".join(map(str, TOP_CAMERA))}" xyaxes="{top}" fovy="45"/>\n    '
            f'<camera name="left" pos="{" ".join(map(str, LEFT_CAMERA))}" xyaxes="{left}" fovy="45"/>'
        )

    def _scene_xml(self) -> str:
        cameras = self._cameras_xml()
        cubes = [_cube_body("box", BOX_RGBA, (0.27, 0.1))] + [
            _cube_body(f"distractor{i}", DISTRACTOR_RGBA[i % len(DISTRACTOR_RGBA)], (0.3, 0.3 + 0.1 * i))
            for i in range(self.num_distractors)
        ]
        container_xml = "\n      ".join(self._container_geoms())
        objects = (
            f'<body name="container" mocap="true" pos="0.4 -0.15 0">\n      {container_xml}\n    </body>'
            + "\n    "
            + "\n    ".join(cubes + self._static_geoms())
        )
        return arm_lib.tabletop_scene(
            self.task_id, cameras, objects, back_wall=self.back_wall, sun_dir=self.sun_dir
        )

    def _build(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        return arm_lib.compile_scene(self._scene_xml())

    # -- placement --------------------------------------------------------------------------------
    def sample_layout(self, rng: np.random.Generator) -> Layout:
        """The initial placement drawn from ``rng`` (the only randomness of a reset)."""
        (bx0, bx1), (by0, by1) = self.box_region
        box_xy = np.array([rng.uniform(bx0, bx1), rng.uniform(by0, by1)])
        box_yaw = float(np.arctan2(box_xy[1], box_xy[0]) + rng.uniform(-1, 1) * self.box_yaw_noise)
        (cx0, cx1), (cy0, cy1) = self.container_region
        container_xy = np.array([rng.uniform(cx0, cx1), rng.uniform(cy0, cy1)])
        layout = Layout(box_xy, box_yaw, container_xy, float(np.arctan2(container_xy[1], container_xy[0])))
        (dx0, dx1), (dy0, dy1) = self.distractor_region
        for _ in range(1000 * self.num_distractors):
            if len(layout.distractors) == self.num_distractors:
                break
            xy = np.array([rng.uniform(dx0, dx1), rng.uniform(dy0, dy1)])
            if self._distractor_ok(xy, layout):
                layout.distractors.append((xy, float(rng.uniform(-np.pi, np.pi))))
        if len(layout.distractors) < self.num_distractors:
            raise RuntimeError(
                f"{self.task_id}: no room for {self.num_distractors} distractors; widen distractor_region"
            )
        return layout

    def _distractor_ok(self, xy: np.ndarray, layout: Layout) -> bool:
        others = [layout.box_xy] + [d for d, _ in layout.distractors]
        if min(np.linalg.norm(xy - p) for p in others) < MIN_GAP:
            return False
        c, s = np.cos(layout.container_yaw), np.sin(layout.container_yaw)
        rel = xy - layout.container_xy
        local = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
        if (np.abs(local) < np.asarray(self.container_half_outer) + 0.035).all():
            return False
        # Keep clear of where the open gripper comes down on the target: the fingers reach 0.053 m
        # to each side, the palm and wrist up to 0.15 m behind it (towards the base).
        radial = layout.box_xy / np.linalg.norm(layout.box_xy)
        rel = xy - layout.box_xy
        along, across = float(rel @ radial), float(abs(rel[0] * radial[1] - rel[1] * radial[0]))
        return not (across < 0.09 and -0.17 < along < 0.08)

    def _initialize(self, rng: np.random.Generator) -> None:
        self.arm.set_qpos(self.data, arm_lib.HOME_QPOS)
        self._place(self.sample_layout(rng))

    def _place(self, layout: Layout) -> None:
        """Put the box, the distractors and the container where ``layout`` says."""
        self._set_free(self._box_qadr, layout.box_xy, layout.box_yaw)
        for qadr, (xy, yaw) in zip(self._distractor_qadr, layout.distractors, strict=True):
            self._set_free(qadr, xy, yaw)
        self.data.mocap_pos[self._container_mocap] = [*layout.container_xy, 0.0]
        self.data.mocap_quat[self._container_mocap] = _yaw_quat(layout.container_yaw)

    def _set_free(self, qadr: int, xy: np.ndarray, yaw: float, z: float = BOX_HALF) -> None:
        self.data.qpos[qadr : qadr + 3] = [xy[0], xy[1], z]
        self.data.qpos[qadr + 3 : qadr + 7] = _yaw_quat(yaw)

    def set_box_pose(self, pos: np.ndarray, yaw: float = 0.0, which: str = "box") -> None:
        """Put the target (``which="box"``) or cube ``distractor<i>`` at ``pos`` (3,) with zero velocity.

        For crafted states (tests, debugging); run ``mujoco.mj_forward`` or ``step`` afterwards.
        """
        joint = self.model.joint(f"{which}_joint")
        self._set_free(joint.qposadr[0], np.asarray(pos[:2]), yaw, float(pos[2]))
        self.data.qvel[joint.dofadr[0] : joint.dofadr[0] + 6] = 0.0

    # -- robot ------------------------------------------------------------------------------------
    def get_qpos(self) -> np.ndarray:
        return self.arm.get_qpos(self.data)

    def get_qvel(self) -> np.ndarray:
        return self.arm.get_qvel(self.data)

    def _apply_action(self, action: np.ndarray) -> None:
        self.arm.apply_action(self.data, action)

    # -- reward -----------------------------------------------------------------------------------
    def _container_rot(self) -> np.ndarray:
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, self.data.mocap_quat[self._container_mocap])
        return mat.reshape(3, 3)

    def container_point(self, local: np.ndarray) -> np.ndarray:
        """World position (3,) of ``local`` (3,) given in the container's frame."""
        return self.data.mocap_pos[self._container_mocap] + self._container_rot() @ np.asarray(local, float)

    def _finger_touch(self, geom: int) -> tuple[bool, bool]:
        """Whether the left / right finger touches ``geom`` now."""
        n = self.data.ncon
        if n == 0:
            return False, False
        pairs = self.data.contact.geom[:n]
        hits = pairs[(pairs == geom).any(axis=1)]
        left, right = self.arm.finger_geoms
        return bool((hits == left).any()), bool((hits == right).any())

    def box_placed(self, geom: int | None = None) -> bool:
        """The cube with ``geom`` (default: the target box) rests, released, inside the container."""
        geom = self._box_geom if geom is None else geom
        body = self.model.geom_bodyid[geom]
        local = self._container_rot().T @ (self.data.xpos[body] - self.data.mocap_pos[self._container_mocap])
        if not self._inside(local) or any(self._finger_touch(geom)):
            return False
        vel = np.empty(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
        return float(np.linalg.norm(vel[3:])) < REST_SPEED

    def success(self) -> bool:
        return self.box_placed()

    def reward(self) -> int:
        if self.box_placed():
            return 4
        box = self.data.xpos[self._box_body]
        left, right = self._finger_touch(self._box_geom)
        if left and right:
            return 3 if box[2] - BOX_HALF >= LIFT_MARGIN else 2
        ee = self.data.site_xpos[self.arm.ee_site]
        return 1 if np.linalg.norm(ee - box) < REACH_DIST else 0

    # -- expert -----------------------------------------------------------------------------------
    def expert_waypoints(self, layout: Layout) -> list[Waypoint]:
        """The expert's ``ee`` path for ``layout``; waypoint orientations are in the radial frame
        (identity = level, pointing away from the base at the waypoint's own position)."""
        home, _ = self.arm.ee_pose(arm_lib.HOME_QPOS)
        above = np.array([*layout.box_xy, self.above_z])
        grasp = np.array([*layout.box_xy, self.grasp_z])
        return [
            Waypoint(0, home, LEVEL, 1.0),
            Waypoint(self.t_above, above, LEVEL, 1.0),
            Waypoint(self.t_down, grasp, LEVEL, 1.0),
            Waypoint(self.t_close, grasp, LEVEL, 1.0),
            Waypoint(self.t_closed, grasp, LEVEL, 0.0),
            *self._place_waypoints(self.t_closed, layout),
        ]

    def expert_actions(self, seed: int) -> np.ndarray:
        """Joint-space plan (episode_len, 7) for the reset of ``seed``; touches no task state."""
        return self._plan(self.expert_waypoints(self.sample_layout(np.random.default_rng(seed))), seed)

    def _plan(self, wps: list[Waypoint], seed: int) -> np.ndarray:
        """Joint-space plan (episode_len, 7) along the waypoints ``wps`` (of the reset of ``seed``)."""
        poses, grip = [], []
        world = np.empty(4)
        for t in range(self.episode_len):
            xyz, quat, g = interpolate(wps, t)
            mujoco.mju_mulQuat(world, arm_lib.radial_quat(xyz[:2]), quat)
            poses.append((xyz, world.copy()))
            grip.append(g)
        actions, ik_err = self.arm.plan(poses, grip, arm_lib.HOME_QPOS)
        if ik_err > 1e-3:  # a waypoint out of reach: fail loudly rather than record a sloppy demo
            msg = f"{self.task_id} seed {seed}: expert path out of reach (IK error {ik_err:.4f} m)"
            raise RuntimeError(msg)
        return actions


class BoxInCabinetTask(BoxTask):
    """Put Box In Cabinet: carry the box into a roofed cabinet whose open front faces the robot.

    Cabinet: inner depth 0.12 m (away from the base), width 0.16 m, height 0.12 m, on the robot's
    right. Its roof overhangs the front by 2 cm, so the top camera cannot see inside; its left side
    is a glass panel, so the left camera can. Floor centre x in U[0.40, 0.45], y in U[-0.18, -0.10]
    m. Placed = box centre inside the inner volume (below the roof), released and at rest. The
    expert lifts the box 5 cm, brings it level in front of the opening and slides it in.
    """

    task_id = "box_in_cabinet"
    container_region = ((0.40, 0.45), (-0.18, -0.10))
    depth, width, height, overhang = 0.12, 0.16, 0.12, 0.02
    container_half_outer = (depth / 2 + WALL, width / 2 + WALL)
    glass_rgba = "0.75 0.9 1 0.12"
    carry_z = BOX_HALF + 0.01

    def _container_geoms(self) -> list[str]:
        d, w, h, t, o, rgba = self.depth, self.width, self.height, WALL, self.overhang, self.container_rgba
        return [
            _box_geom("cabinet_back", (d / 2 + t / 2, 0, (h + t) / 2), (t / 2, w / 2 + t, (h + t) / 2), rgba),
            _box_geom("cabinet_glass", (0, w / 2 + t / 2, h / 2), (d / 2, t / 2, h / 2), self.glass_rgba),
            _box_geom("cabinet_right", (0, -w / 2 - t / 2, h / 2), (d / 2, t / 2, h / 2), rgba),
            _box_geom("cabinet_roof", ((t - o) / 2, 0, h + t / 2), ((d + t + o) / 2, w / 2 + t, t / 2), rgba),
        ]

    def _inside(self, local: np.ndarray) -> bool:
        d, w = self.depth / 2, self.width / 2
        return bool(abs(local[0]) < d and abs(local[1]) < w and local[2] < self.height)

    def _place_waypoints(self, t: int, layout: Layout) -> list[Waypoint]:
        inside = np.array([*layout.container_xy, self.carry_z])
        radial = np.append(layout.container_xy / np.linalg.norm(layout.container_xy), 0.0)
        front = inside - radial * (self.depth / 2 + 0.08)
        return [
            Waypoint(t + 30, np.array([*layout.box_xy, self.grasp_z + 0.05]), LEVEL, 0.0),
            Waypoint(t + 80, front, LEVEL, 0.0),
            Waypoint(t + 120, inside, LEVEL, 0.0),
            Waypoint(t + 130, inside, LEVEL, 0.0),
            Waypoint(t + 145, inside, LEVEL, 1.0),
            Waypoint(t + 175, front, LEVEL, 1.0),
            Waypoint(t + 199, front + np.array([0.0, 0.0, 0.08]), LEVEL, 1.0),
        ]


class BoxInBinTask(BoxTask):
    """Put Box In Bin: lift the box over the wall of an open bin and drop it in.

    Bin: inner 0.14 x 0.14 m, walls 0.07 m high, no roof, on the robot's right. Floor centre
    x in U[0.30, 0.40], y in U[-0.20, -0.12] m. Placed = box centre within the inner footprint and
    below the wall top, released and at rest. The expert lifts the box to 0.14 m, carries it over
    the bin, lowers it to 0.10 m (the wrist must clear the near wall) and lets go.
    """

    task_id = "box_in_bin"
    container_region = ((0.30, 0.40), (-0.20, -0.12))
    container_rgba = "0.35 0.55 0.75 1"
    inner, wall_h = 0.14, 0.07
    container_half_outer = (inner / 2 + WALL, inner / 2 + WALL)
    carry_z, drop_z = 0.14, 0.10

    def _container_geoms(self) -> list[str]:
        s, h, t, rgba = self.inner / 2, self.wall_h, WALL, self.container_rgba
        return [
            _box_geom("bin_far", (s + t / 2, 0, h / 2), (t / 2, s + t, h / 2), rgba),
            _box_geom("bin_near", (-s - t / 2, 0, h / 2), (t / 2, s + t, h / 2), rgba),
            _box_geom("bin_left", (0, s + t / 2, h / 2), (s, t / 2, h / 2), rgba),
            _box_geom("bin_right", (0, -s - t / 2, h / 2), (s, t / 2, h / 2), rgba),
        ]

    def _inside(self, local: np.ndarray) -> bool:
        s = self.inner / 2
        return bool(abs(local[0]) < s and abs(local[1]) < s and local[2] < self.wall_h)

    def _place_waypoints(self, t: int, layout: Layout) -> list[Waypoint]:
        above_bin = np.array([*layout.container_xy, self.carry_z])
        low = np.array([*layout.container_xy, self.drop_z])
        return [
            Waypoint(t + 40, np.array([*layout.box_xy, self.carry_z]), LEVEL, 0.0),
            Waypoint(t + 100, above_bin, LEVEL, 0.0),
            Waypoint(t + 125, low, LEVEL, 0.0),
            Waypoint(t + 135, low, LEVEL, 0.0),
            Waypoint(t + 150, low, LEVEL, 1.0),
            Waypoint(t + 180, above_bin, LEVEL, 1.0),
        ]


class BoxInBinDisturbanceTask(BoxInBinTask):
    """Put Box In Bin with Disturbance: the bin task with distractor cubes beside the red target.

    Two distractors (green, blue) with random yaw, centres drawn in x in U[0.16, 0.38],
    y in U[-0.06, 0.26] m and redrawn while closer than 8 cm to another cube, on the bin's
    footprint, or where the open gripper comes down on the target. Only the target in the bin counts.
    """

    task_id = "box_in_bin_disturbance"
    num_distractors = 2


class BoxInBinScreenTask(BoxInBinTask):
    """Put Box In Bin behind a screen: the bin task where ``left`` cannot see the bin.

    Not one of the paper's tasks. It is built so that choosing the camera has room to pay (issue 18,
    Part 2.4): on the paper's pairs the camera a fixed policy takes sees the box and the bin in
    93-100% of every phase (``bench/view_visibility.py``), so a selector has nothing to add there.
    Here a screen stands between the ``left`` camera and the bin: ``left`` still sees the box, the
    reach and the grasp, but not where the bin is; ``top`` sees both, and is the camera that
    policies reach with less often on the bin tasks. A policy that looks from ``left`` until the
    grasp and from ``top`` for the carry sees what each move needs; either camera alone does not.

    Screen: a wall 1 cm thick and ``screen_h`` high at y = ``screen_y``, from x = 0.12 to 0.60 m
    (it ends before the arm's base, so the links pass beside it); the expert carries the box above
    it. Bin: inner ``inner`` m square, drawn from a wider region than ``box_in_bin``'s, so that a
    policy blind to the bin misses it in most episodes.
    """

    task_id = "box_in_bin_screen"
    container_region = ((0.24, 0.46), (-0.26, -0.12))
    inner = 0.11
    container_half_outer = (inner / 2 + WALL, inner / 2 + WALL)
    screen_y, screen_h, screen_x = -0.035, 0.09, (0.12, 0.60)
    carry_z = 0.15
    screen_rgba = "0.55 0.5 0.45 1"

    def _static_geoms(self) -> list[str]:
        (x0, x1), y, h = self.screen_x, self.screen_y, self.screen_h
        half = ((x1 - x0) / 2, WALL / 2, h / 2)
        return [_box_geom("screen", ((x0 + x1) / 2, y, h / 2), half, self.screen_rgba)]
