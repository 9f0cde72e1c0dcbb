"""ACT's Bimanual Insertion on the ALOHA scene that ships with gym-aloha, and its scripted expert.

Two ViperX arms face each other across a table. The left arm picks up the blue socket, the right
arm the red peg; they lift both, meet in mid-air and push the peg into the socket until it touches
the pin inside. The scene files (MJCF and STL meshes) are read from the installed ``gym_aloha``
package; everything else (state/action conventions, reward, placement, expert) is written here.

Conventions follow ACT (tonyzhaozh/act):

- action (14,): per arm (left, then right) 6 absolute joint targets in radians and a gripper
  opening normalised to [0 closed, 1 open]; the normalisation maps ACT's puppet-gripper finger
  positions ``PUPPET_GRIPPER_CLOSE``..``PUPPET_GRIPPER_OPEN`` (metres) to 0..1.
- qpos / qvel (14,): the same layout; the gripper entry is the left finger's slide joint,
  normalised the same way (velocity divided by the open-close range).
- 50 Hz control (10 physics steps of 0.002 s), 400 steps an episode.

The expert follows ACT's recipe: an end-effector waypoint plan runs on a mocap-driven copy of the
scene, and its joint trajectory is what the joint-controlled task replays. Under MuJoCo 3.x ACT's
own plan fails; the fixes (stiff weld, grasp at the settled object height, no start jerk, steeper
grippers, deeper final approach) are described at :class:`InsertionExpert`.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

import maeselect  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import mujoco
import numpy as np

from maeselect.sim.base import Task, TaskError
from maeselect.sim.waypoints import Waypoint, interpolate

JOINT_SCENE = "bimanual_viperx_insertion.xml"
MOCAP_SCENE = "bimanual_viperx_end_effector_insertion.xml"

# ACT's puppet (ViperX) gripper: finger slide position (m) at closed and open, the 0..1 range ends.
PUPPET_GRIPPER_CLOSE = 0.01844
PUPPET_GRIPPER_OPEN = 0.05800
# ACT's reset pose of one arm: waist, shoulder, elbow, forearm_roll, wrist_angle, wrist_rotate, finger.
START_ARM_POSE = np.array([0.0, -0.96, 1.16, 0.0, -0.3, 0.0])
START_FINGER = 0.02239

# ACT's placement ranges (m): x, y uniform in the boxes; objects spawn at z = 0.05, unrotated.
PEG_RANGE = np.array([[0.1, 0.2], [0.4, 0.6]])
SOCKET_RANGE = np.array([[-0.2, -0.1], [0.4, 0.6]])
SPAWN_Z = 0.05

ARMS = ("vx300s_left", "vx300s_right")
ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
SOCKET_GEOMS = ("socket-1", "socket-2", "socket-3", "socket-4")


def normalize_gripper(finger: np.ndarray | float) -> np.ndarray | float:
    """Finger slide position (m) -> opening in [0 closed, 1 open] (ACT's puppet normalisation)."""
    return (finger - PUPPET_GRIPPER_CLOSE) / (PUPPET_GRIPPER_OPEN - PUPPET_GRIPPER_CLOSE)


def unnormalize_gripper(opening: np.ndarray | float) -> np.ndarray | float:
    """Opening in [0 closed, 1 open] -> finger slide position (m)."""
    return PUPPET_GRIPPER_CLOSE + opening * (PUPPET_GRIPPER_OPEN - PUPPET_GRIPPER_CLOSE)


def assets_dir() -> Path:
    """The folder of gym-aloha's scene files; raise :class:`TaskError` when it is missing."""
    try:
        path = Path(str(files("gym_aloha") / "assets"))
    except ModuleNotFoundError as e:
        raise TaskError("task 'insertion' needs the gym-aloha package (pip install gym-aloha)") from e
    for name in (JOINT_SCENE, MOCAP_SCENE):
        if not (path / name).is_file():
            raise TaskError(f"gym-aloha scene file {path / name} is missing; reinstall gym-aloha")
    return path


def load_spec(name: str) -> mujoco.MjSpec:
    """Parse one of gym-aloha's scene files; includes and meshes resolve against its folder."""
    return mujoco.MjSpec.from_file(str(assets_dir() / name))


def sample_object_positions(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Spawn positions (3,) of the peg and the socket drawn from ``rng`` (ACT's ranges)."""
    peg = np.array([*rng.uniform(PEG_RANGE[:, 0], PEG_RANGE[:, 1]), SPAWN_Z])
    socket = np.array([*rng.uniform(SOCKET_RANGE[:, 0], SOCKET_RANGE[:, 1]), SPAWN_Z])
    return peg, socket


class ContactStages:
    """ACT's insertion reward stages from the contacts of a scene with gym-aloha's geom names.

    Geoms are sorted into groups: ``peg``, ``socket`` (its four walls), ``pin``, ``table``,
    ``left`` / ``right`` (either finger of that arm).
    """

    GROUPS = ("peg", "socket", "pin", "table", "left", "right")

    def __init__(self, model: mujoco.MjModel):
        group = np.zeros(model.ngeom, dtype=np.int64)
        code = {name: i + 1 for i, name in enumerate(self.GROUPS)}
        group[model.geom("red_peg").id] = code["peg"]
        for name in SOCKET_GEOMS:
            group[model.geom(name).id] = code["socket"]
        group[model.geom("pin").id] = code["pin"]
        group[model.geom("table").id] = code["table"]
        for arm, key in zip(ARMS, ("left", "right"), strict=True):
            for finger in ("10_left_gripper_finger", "10_right_gripper_finger"):
                group[model.geom(f"{arm}/{finger}").id] = code[key]
        self._geom_group = group
        self._names = ("",) + self.GROUPS

    def contacts(self, data: mujoco.MjData) -> set[frozenset[str]]:
        """Unordered pairs of groups in contact in ``data`` (as of its last collision pass)."""
        if data.ncon == 0:
            return set()
        pairs = self._geom_group[data.contact.geom[:data.ncon]]
        return {frozenset((self._names[a], self._names[b])) for a, b in pairs.tolist() if a and b}

    def reward(self, data: mujoco.MjData) -> int:
        """The stage 0..4 of ``data``; each stage replaces the last, as in ACT."""
        touching = self.contacts(data)
        touch = lambda a, b: frozenset((a, b)) in touching
        grasped = touch("left", "socket") and touch("right", "peg")
        on_table = touch("peg", "table") or touch("socket", "table")
        reward = 0
        if grasped:
            reward = 1
        if grasped and not on_table:
            reward = 2
        if touch("peg", "socket") and not on_table:
            reward = 3
        if touch("peg", "pin"):
            reward = 4
        return reward


class _Scene:
    """Addresses shared by the joint and the mocap scene: arm joints, fingers, the two objects."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        jnt = lambda name: model.joint(name)
        self.arm_qpos = np.array([[jnt(f"{a}/{j}").qposadr[0] for j in ARM_JOINTS] for a in ARMS])
        self.arm_dof = np.array([[jnt(f"{a}/{j}").dofadr[0] for j in ARM_JOINTS] for a in ARMS])
        self.finger_qpos = np.array([[jnt(f"{a}/{f}").qposadr[0] for f in ("left_finger", "right_finger")]
                                     for a in ARMS])
        self.finger_dof = np.array([[jnt(f"{a}/{f}").dofadr[0] for f in ("left_finger", "right_finger")]
                                    for a in ARMS])
        self.peg_qpos = jnt("red_peg_joint").qposadr[0]
        self.socket_qpos = jnt("blue_socket_joint").qposadr[0]

    def set_reset_pose(self, data: mujoco.MjData, peg: np.ndarray, socket: np.ndarray) -> None:
        """Arms at ACT's start pose, objects at their spawn positions with identity orientation."""
        for arm in range(2):
            data.qpos[self.arm_qpos[arm]] = START_ARM_POSE
            data.qpos[self.finger_qpos[arm]] = (START_FINGER, -START_FINGER)
        data.qpos[self.peg_qpos:self.peg_qpos + 7] = (*peg, 1.0, 0.0, 0.0, 0.0)
        data.qpos[self.socket_qpos:self.socket_qpos + 7] = (*socket, 1.0, 0.0, 0.0, 0.0)

    def qpos14(self, data: mujoco.MjData) -> np.ndarray:
        """(14,) arm joints and normalised left-finger opening, left arm first."""
        out = np.empty(14)
        for arm in range(2):
            out[7 * arm:7 * arm + 6] = data.qpos[self.arm_qpos[arm]]
            out[7 * arm + 6] = normalize_gripper(data.qpos[self.finger_qpos[arm, 0]])
        return out

    def qvel14(self, data: mujoco.MjData) -> np.ndarray:
        """(14,) arm joint velocities and the normalised left-finger velocity, left arm first."""
        out = np.empty(14)
        for arm in range(2):
            out[7 * arm:7 * arm + 6] = data.qvel[self.arm_dof[arm]]
            out[7 * arm + 6] = data.qvel[self.finger_dof[arm, 0]] / (PUPPET_GRIPPER_OPEN - PUPPET_GRIPPER_CLOSE)
        return out


def _quat_about_y(degrees: float) -> np.ndarray:
    half = np.deg2rad(degrees) / 2
    return np.array([np.cos(half), 0.0, np.sin(half), 0.0])


class InsertionExpert:
    """ACT-style scripted insertion on a mocap-driven copy of the scene.

    Each gripper is welded to a mocap body placed at its tool point (between the fingertips,
    0.135 m ahead of the gripper link); the plan moves the two mocap bodies through waypoints and
    the arms follow. What makes it work under MuJoCo 3.x (ACT's original plan fails on every seed):

    - the weld's ``solimp`` is stiffened to (0.95, 0.99, 0.001) in this copy only: gym-aloha's
      (0.25, 0.25) leaves the gripper centimetres and degrees off its target against the arms'
      joint friction;
    - the object poses are read after they have fallen from the spawn height to rest (a settling
      run with the same seed), so the grippers close around the objects, not above them;
    - the mocap bodies start at the pose the gripper has at reset (no jerk on the first step);
    - grippers pitched 60 degrees down, meeting at x = -+0.10, y = 0.5, z = 0.15, then a final
      approach to x = -+0.045 (ACT's -+0.05 only brings the peg up to the pin).

    Args:
        settle_steps: control steps the settling run lets the objects fall before reading them.
    """

    # Plan timing (control steps) and geometry; see the class docstring.
    T_ABOVE, T_DOWN, T_CLOSE, T_MEET, T_INSERT = 90, 130, 160, 240, 330
    ABOVE_DZ = 0.08
    GRASP_DZ = 0.0
    PITCH_DEG = 60.0
    MEET = np.array([0.10, 0.5, 0.15])
    INSERT_X = 0.045

    def __init__(self, settle_steps: int = 25, weld_solimp=(0.95, 0.99, 0.001, 0.5, 2.0)):
        spec = load_spec(MOCAP_SCENE)
        for eq in spec.equalities:
            eq.solimp = list(weld_solimp)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.scene = _Scene(self.model)
        self.settle_steps = settle_steps
        self.substeps = max(1, round(0.02 / self.model.opt.timestep))
        self._mocap = [self.model.body(f"mocap_{side}").mocapid[0] for side in ("left", "right")]
        self._gripper = [self.model.body(f"{a}/gripper_link").id for a in ARMS]
        # The weld holds the gripper link at ``rel`` in the mocap frame (eq_data: anchor, relpos, relquat).
        self._rel = []
        for eq in range(self.model.neq):
            pos, quat = np.empty(3), np.empty(4)
            mujoco.mju_negPose(pos, quat, self.model.eq_data[eq, 3:6], self.model.eq_data[eq, 6:10])
            self._rel.append((pos, quat))
        self.stages = ContactStages(self.model)
        self._finger_ctrl = np.array([[np.flatnonzero(self.model.actuator_trnid[:, 0] == self.model.joint(
            f"{a}/{f}").id)[0] for f in ("left_finger", "right_finger")] for a in ARMS])

    def _reset(self, peg: np.ndarray, socket: np.ndarray) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.scene.set_reset_pose(d, peg, socket)
        mujoco.mj_kinematics(m, d)
        # Put each mocap body where the weld is already satisfied at the reset pose.
        for arm in range(2):
            pos, quat = np.empty(3), np.empty(4)
            rel_pos, rel_quat = self._rel[arm]
            mujoco.mju_mulPose(pos, quat, d.xpos[self._gripper[arm]], d.xquat[self._gripper[arm]], rel_pos, rel_quat)
            d.mocap_pos[self._mocap[arm]] = pos
            d.mocap_quat[self._mocap[arm]] = quat
        self._set_grippers(START_FINGER_OPENING, START_FINGER_OPENING)
        mujoco.mj_forward(m, d)

    def _set_grippers(self, left: float, right: float) -> None:
        for arm, opening in enumerate((left, right)):
            finger = unnormalize_gripper(opening)
            self.data.ctrl[self._finger_ctrl[arm]] = (finger, -finger)

    def _step(self) -> None:
        mujoco.mj_step(self.model, self.data, nstep=self.substeps)

    def settled_objects(self, peg: np.ndarray, socket: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rest positions (3,) of the peg and socket spawned at ``peg``/``socket``, arms held still."""
        self._reset(peg, socket)
        for _ in range(self.settle_steps):
            self._step()
        q = self.data.qpos
        return q[self.scene.peg_qpos:self.scene.peg_qpos + 3].copy(), q[self.scene.socket_qpos:self.scene.socket_qpos + 3].copy()

    def plan(self, peg: np.ndarray, socket: np.ndarray) -> tuple[list[Waypoint], list[Waypoint]]:
        """Tool-point waypoints (left arm: socket, right arm: peg) for settled object positions."""
        d = self.data
        plans = []
        for arm, (obj, sign) in enumerate(((socket, -1.0), (peg, 1.0))):
            start_pos = d.mocap_pos[self._mocap[arm]].copy()
            start_quat = d.mocap_quat[self._mocap[arm]].copy()
            # The right mocap frame is the left's turned 180 deg about z, so "down" is the opposite pitch.
            pick = _quat_about_y(-sign * self.PITCH_DEG)
            above = obj + np.array([0.0, 0.0, self.ABOVE_DZ])
            grasp = np.array([obj[0], obj[1], obj[2] + self.GRASP_DZ])
            meet = np.array([sign * self.MEET[0], self.MEET[1], self.MEET[2]])
            insert = np.array([sign * self.INSERT_X, self.MEET[1], self.MEET[2]])
            plans.append([
                Waypoint(0, start_pos, start_quat, 0.0),
                Waypoint(self.T_ABOVE, above, pick, 1.0),
                Waypoint(self.T_DOWN, grasp, pick, 1.0),
                Waypoint(self.T_CLOSE, grasp, pick, 0.0),
                Waypoint(self.T_MEET, meet, pick, 0.0),
                Waypoint(self.T_INSERT, insert, pick, 0.0),
                Waypoint(InsertionTask.episode_len, insert, pick, 0.0),
            ])
        return plans[0], plans[1]

    def rollout(self, peg: np.ndarray, socket: np.ndarray, episode_len: int) -> tuple[np.ndarray, np.ndarray]:
        """Run the plan from spawn positions; (episode_len, 14) joint actions and per-step rewards."""
        settled_peg, settled_socket = self.settled_objects(peg, socket)
        self._reset(peg, socket)
        left, right = self.plan(settled_peg, settled_socket)
        actions = np.empty((episode_len, 14))
        rewards = np.empty(episode_len, dtype=np.int64)
        for t in range(episode_len):
            openings = []
            for arm, wps in enumerate((left, right)):
                xyz, quat, opening = interpolate(wps, t)
                self.data.mocap_pos[self._mocap[arm]] = xyz
                self.data.mocap_quat[self._mocap[arm]] = quat
                openings.append(opening)
            self._set_grippers(*openings)
            self._step()
            # Target of step t: where the mocap-driven arm got to; the gripper: its command (as ACT).
            actions[t] = self.scene.qpos14(self.data)
            actions[t, 6], actions[t, 13] = openings
            rewards[t] = self.stages.reward(self.data)
        return actions, rewards


START_FINGER_OPENING = float(normalize_gripper(START_FINGER))


class InsertionTask(Task):
    """ACT's Bimanual Insertion (joint-position control, 14-D, 50 Hz, 400 steps).

    Cameras (public name -> scene camera): ``top`` -> ``top``; ``front`` -> ``angle`` (the paper's
    "front" view of this task is ACT's ``angle`` camera, looking at the table from the front and
    above); ``front_close``, ``left_pillar``, ``right_pillar``, ``left_wrist``, ``right_wrist`` keep
    their scene names.

    Reward stages (each replaces the last, as in ACT): 1 ``touched`` = a left-arm finger touches the
    socket and a right-arm finger touches the peg; 2 ``lifted`` = both touched and neither object
    touches the table; 3 ``peg_in_socket`` = the peg touches a socket wall while neither object
    touches the table; 4 ``inserted`` = the peg touches the pin. Success is stage 4.
    """

    task_id = "insertion"
    cameras = {
        "top": "top",
        "front": "angle",
        "left_wrist": "left_wrist",
        "right_wrist": "right_wrist",
        "front_close": "front_close",
        "left_pillar": "left_pillar",
        "right_pillar": "right_pillar",
    }
    default_cameras = ("top", "front")
    action_dim = 14
    state_dim = 14
    fps = 50
    episode_len = 400
    max_reward = 4
    reward_stages = ("touched", "lifted", "peg_in_socket", "inserted")

    def __init__(self) -> None:
        super().__init__()
        self._expert: InsertionExpert | None = None

    def _build(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        model = load_spec(JOINT_SCENE).compile()
        data = mujoco.MjData(model)
        self.scene = _Scene(model)
        # Actuator order in the scene: per arm 6 joints, then the two fingers (fingers mirror).
        ctrl = lambda arm, name: int(np.flatnonzero(model.actuator_trnid[:, 0] == model.joint(f"{ARMS[arm]}/{name}").id)[0])
        self._arm_ctrl = np.array([[ctrl(a, j) for j in ARM_JOINTS] for a in range(2)])
        self._finger_ctrl = np.array([[ctrl(a, f) for f in ("left_finger", "right_finger")] for a in range(2)])
        self.stages = ContactStages(model)
        return model, data

    def _initialize(self, rng: np.random.Generator) -> None:
        peg, socket = sample_object_positions(rng)
        self.scene.set_reset_pose(self.data, peg, socket)
        # Hold the reset pose until the first action arrives.
        self._apply_action(self.scene.qpos14(self.data))

    def object_spawn(self, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """Spawn positions (3,) of the peg and socket for ``seed`` (what :meth:`reset` places)."""
        return sample_object_positions(np.random.default_rng(seed))

    def get_qpos(self) -> np.ndarray:
        return self.scene.qpos14(self.data)

    def get_qvel(self) -> np.ndarray:
        return self.scene.qvel14(self.data)

    def _apply_action(self, action: np.ndarray) -> None:
        ctrl = self.data.ctrl
        for arm in range(2):
            ctrl[self._arm_ctrl[arm]] = action[7 * arm:7 * arm + 6]
            finger = unnormalize_gripper(action[7 * arm + 6])
            ctrl[self._finger_ctrl[arm]] = (finger, -finger)

    def contacts(self) -> set[frozenset[str]]:
        """Unordered pairs of contact groups touching now; see :class:`ContactStages`."""
        return self.stages.contacts(self.data)

    def reward(self) -> int:
        return self.stages.reward(self.data)

    def expert_actions(self, seed: int) -> np.ndarray:
        """(400, 14) joint targets from the mocap expert for the objects of ``seed``."""
        if self._expert is None:
            self._expert = InsertionExpert()
        peg, socket = self.object_spawn(seed)
        actions, _ = self._expert.rollout(peg, socket, self.episode_len)
        return actions
