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

# isort: split
import mujoco
import numpy as np

from maeselect.sim.base import Task, TaskError
from maeselect.sim.waypoints import Waypoint, interpolate

JOINT_SCENE = "bimanual_viperx_insertion.xml"
MOCAP_SCENE = "bimanual_viperx_end_effector_insertion.xml"

# ACT's puppet (ViperX) gripper: finger slide position (m) at closed and open, the 0..1 range ends.
PUPPET_GRIPPER_CLOSE = 0.01844
PUPPET_GRIPPER_OPEN = 0.05800
GRIPPER_RANGE = PUPPET_GRIPPER_OPEN - PUPPET_GRIPPER_CLOSE
# ACT's reset pose of one arm: waist, shoulder, elbow, forearm_roll, wrist_angle, wrist_rotate, finger.
START_ARM_POSE = np.array([0.0, -0.96, 1.16, 0.0, -0.3, 0.0])
START_FINGER = 0.02239

# ACT's placement ranges (m): x, y uniform in the boxes; objects spawn at z = 0.05, unrotated.
PEG_RANGE = np.array([[0.1, 0.2], [0.4, 0.6]])
SOCKET_RANGE = np.array([[-0.2, -0.1], [0.4, 0.6]])
SPAWN_Z = 0.05

ARMS = ("vx300s_left", "vx300s_right")
ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
FINGERS = ("left_finger", "right_finger")
SOCKET_GEOMS = ("socket-1", "socket-2", "socket-3", "socket-4")


def normalize_gripper(finger: np.ndarray | float) -> np.ndarray | float:
    """Finger slide position (m) -> opening in [0 closed, 1 open] (ACT's puppet normalisation)."""
    return (finger - PUPPET_GRIPPER_CLOSE) / GRIPPER_RANGE


def unnormalize_gripper(opening: np.ndarray | float) -> np.ndarray | float:
    """Opening in [0 closed, 1 open] -> finger slide position (m)."""
    return PUPPET_GRIPPER_CLOSE + opening * GRIPPER_RANGE


START_FINGER_OPENING = float(normalize_gripper(START_FINGER))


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


def actuator_of(model: mujoco.MjModel, joint: str) -> int:
    """Index of the actuator driving ``joint``."""
    ids = np.flatnonzero(model.actuator_trnid[:, 0] == model.joint(joint).id)
    if len(ids) != 1:
        raise TaskError(f"joint {joint!r} has {len(ids)} actuators in the scene; expected 1")
    return int(ids[0])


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
        return {frozenset((self._names[a], self._names[b])) for a, b in pairs.tolist() if a and b and a != b}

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


class SceneIndex:
    """Addresses shared by the joint and the mocap scene: arm joints, fingers, the two objects."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        jnt = lambda name: model.joint(name)
        self.arm_qpos = np.array([[jnt(f"{a}/{j}").qposadr[0] for j in ARM_JOINTS] for a in ARMS])
        self.arm_dof = np.array([[jnt(f"{a}/{j}").dofadr[0] for j in ARM_JOINTS] for a in ARMS])
        self.finger_qpos = np.array([[jnt(f"{a}/{f}").qposadr[0] for f in FINGERS] for a in ARMS])
        self.finger_dof = np.array([[jnt(f"{a}/{f}").dofadr[0] for f in FINGERS] for a in ARMS])
        self.peg_qpos = jnt("red_peg_joint").qposadr[0]
        self.socket_qpos = jnt("blue_socket_joint").qposadr[0]
        self.peg_dof = jnt("red_peg_joint").dofadr[0]
        self.socket_dof = jnt("blue_socket_joint").dofadr[0]

    def set_reset_pose(self, data: mujoco.MjData, peg: np.ndarray, socket: np.ndarray) -> None:
        """Arms at ACT's start pose, objects at their spawn positions with identity orientation."""
        for arm in range(2):
            data.qpos[self.arm_qpos[arm]] = START_ARM_POSE
            data.qpos[self.finger_qpos[arm]] = (START_FINGER, -START_FINGER)
        data.qpos[self.peg_qpos:self.peg_qpos + 7] = (*peg, 1.0, 0.0, 0.0, 0.0)
        data.qpos[self.socket_qpos:self.socket_qpos + 7] = (*socket, 1.0, 0.0, 0.0, 0.0)

    def object_poses(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Free-joint poses (7,) (xyz, wxyz quaternion) of the peg and the socket (copies)."""
        return (data.qpos[self.peg_qpos:self.peg_qpos + 7].copy(),
                data.qpos[self.socket_qpos:self.socket_qpos + 7].copy())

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
            out[7 * arm + 6] = data.qvel[self.finger_dof[arm, 0]] / GRIPPER_RANGE
        return out


def _quat_about_y(degrees: float) -> np.ndarray:
    half = np.deg2rad(degrees) / 2
    return np.array([np.cos(half), 0.0, np.sin(half), 0.0])


class InsertionExpert:
    """ACT-style scripted insertion on a mocap-driven copy of the scene.

    Each gripper is welded to a mocap body at its tool point (0.135 m ahead of the gripper link,
    by the fingertips); the two mocap bodies move through waypoints and the arms follow. The plan:
    open above the object, descend, close, lift, carry the objects to a meeting pose, push the peg
    into the socket and hold. :meth:`rollout` returns the arm joint angles reached after every
    step (the replay's targets) and the gripper commands, as ACT's ``record_sim_episodes`` does.

    What makes it work under MuJoCo 3.x (ACT's own waypoints fail on every seed):

    - the weld's ``solimp`` is stiffened to (0.95, 0.99, 0.001) in this copy only: gym-aloha's
      (0.25, 0.25) leaves the gripper centimetres and degrees off target against the arms' large
      joint friction;
    - the objects spawn at z = 0.05 and fall to rest within about 0.1 s; their positions are read
      from a settling run with the same spawn, so the grippers close around them, not above them
      (the tool point stays at least ``GRASP_MIN_Z`` high so the fingertips clear the table);
    - the mocap bodies start where the grippers are at the reset pose (no jerk on the first step);
    - grippers pitched 60 degrees down; the objects' centres meet at x = -+0.10, y = 0.5,
      z = 0.15, then close to 0.09 apart, 1 cm past the point where the peg touches the pin
      (0.10), so the contact does not hinge on millimetres (with tool-point targets, ACT's -+0.05
      reached the pin on about 19 of 30 seeds, shared/anchors.md). The meeting and insertion
      targets are set at the end of the lift from each object's measured offset to its tool
      point, so a grasp a few millimetres off centre does not misalign peg and socket.

    Args:
        fps: control rate (Hz); each control step runs ``1 / (fps * timestep)`` physics steps.
        settle_steps: control steps the settling run lets the objects fall before reading them.
        weld_solimp: ``solimp`` of the two gripper welds.
    """

    # Plan timing (control steps) and geometry (m); see the class docstring.
    T_ABOVE, T_DOWN, T_CLOSE, T_LIFT, T_MEET, T_INSERT = 90, 130, 160, 190, 260, 330
    ABOVE_DZ = 0.08
    GRASP_MIN_Z = 0.02
    """Lowest tool-point height: the fingertips reach about 0.015 m below it, the table is at z = 0."""
    LIFT_DZ = 0.06
    PITCH_DEG = 60.0
    MEET = np.array([0.10, 0.5, 0.15])
    """Where the object centres meet (x mirrored): socket at -x, peg at +x, well clear of each other."""
    INSERT_GAP = 0.09
    """Final distance of the peg's centre from the socket's; the peg reaches the pin below 0.10."""

    def __init__(self, fps: int = 50, settle_steps: int = 25,
                 weld_solimp: tuple[float, ...] = (0.95, 0.99, 0.001, 0.5, 2.0)):
        spec = load_spec(MOCAP_SCENE)
        for eq in spec.equalities:
            eq.solimp = list(weld_solimp)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.scene = SceneIndex(self.model)
        self.settle_steps = settle_steps
        self.substeps = max(1, round(1.0 / (fps * self.model.opt.timestep)))
        self._mocap = [self.model.body(f"mocap_{side}").mocapid[0] for side in ("left", "right")]
        self._gripper = [self.model.body(f"{a}/gripper_link").id for a in ARMS]
        # eq_data[3:10] is the gripper link's pose in its mocap body's frame (taken from qpos0 at
        # compile time); its inverse places a mocap body given where its gripper is.
        self._rel = []
        for side in ("left", "right"):
            eq = self._weld_of(f"mocap_{side}")
            pos, quat = np.empty(3), np.empty(4)
            mujoco.mju_negPose(pos, quat, self.model.eq_data[eq, 3:6], self.model.eq_data[eq, 6:10])
            self._rel.append((pos, quat))
        self.stages = ContactStages(self.model)
        self._finger_ctrl = np.array([[actuator_of(self.model, f"{a}/{f}") for f in FINGERS] for a in ARMS])

    def _weld_of(self, mocap_body: str) -> int:
        body = self.model.body(mocap_body).id
        ids = np.flatnonzero((self.model.eq_type == mujoco.mjtEq.mjEQ_WELD) & (self.model.eq_obj1id == body))
        if len(ids) != 1:
            raise TaskError(f"{MOCAP_SCENE}: expected one weld on {mocap_body!r}, found {len(ids)}")
        return int(ids[0])

    def _reset(self, peg: np.ndarray, socket: np.ndarray) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.scene.set_reset_pose(d, peg, socket)
        mujoco.mj_kinematics(m, d)
        # Put each mocap body where the weld is already satisfied at the reset pose.
        for arm in range(2):
            pos, quat = np.empty(3), np.empty(4)
            body = self._gripper[arm]
            mujoco.mju_mulPose(pos, quat, d.xpos[body], d.xquat[body], *self._rel[arm])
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
        peg, socket = self.scene.object_poses(self.data)
        return peg[:3], socket[:3]

    def plan_grasp(self, peg: np.ndarray, socket: np.ndarray) -> list[list[Waypoint]]:
        """Tool-point waypoints up to the lift (left arm: socket, right arm: peg), from rest positions."""
        d = self.data
        plans = []
        for arm, (obj, sign) in enumerate(((socket, -1.0), (peg, 1.0))):
            # The right mocap frame is the left's turned 180 deg about z, so "down" is the opposite pitch.
            pick = _quat_about_y(-sign * self.PITCH_DEG)
            grasp = np.array([obj[0], obj[1], max(obj[2], self.GRASP_MIN_Z)])
            plans.append([
                Waypoint(0, d.mocap_pos[self._mocap[arm]].copy(), d.mocap_quat[self._mocap[arm]].copy(), 0.0),
                Waypoint(self.T_ABOVE, grasp + [0.0, 0.0, self.ABOVE_DZ], pick, 1.0),
                Waypoint(self.T_DOWN, grasp, pick, 1.0),
                Waypoint(self.T_CLOSE, grasp, pick, 0.0),
                Waypoint(self.T_LIFT, grasp + [0.0, 0.0, self.LIFT_DZ], pick, 0.0),
            ])
        return plans

    def plan_insert(self, plans: list[list[Waypoint]], episode_len: int) -> None:
        """Append the meeting and insertion waypoints, placing the held objects' centres.

        Called at the end of the lift: each object's offset from its tool point is measured in
        the simulation, so the objects (not the grippers) are aligned however they were grasped.
        """
        d = self.data
        peg, socket = self.scene.object_poses(d)
        for arm, (obj, sign) in enumerate(((socket, -1.0), (peg, 1.0))):
            offset = obj[:3] - d.mocap_pos[self._mocap[arm]]
            pick = plans[arm][-1].quat
            meet = np.array([sign * self.MEET[0], self.MEET[1], self.MEET[2]]) - offset
            insert = np.array([sign * self.INSERT_GAP / 2, self.MEET[1], self.MEET[2]]) - offset
            plans[arm] += [
                Waypoint(self.T_MEET, meet, pick, 0.0),
                Waypoint(self.T_INSERT, insert, pick, 0.0),
                Waypoint(episode_len, insert, pick, 0.0),
            ]

    def rollout(self, peg: np.ndarray, socket: np.ndarray, episode_len: int) -> tuple[np.ndarray, np.ndarray]:
        """Run the plan from spawn positions; (episode_len, 14) joint actions and (episode_len,) rewards."""
        settled_peg, settled_socket = self.settled_objects(peg, socket)
        self._reset(peg, socket)
        plans = self.plan_grasp(settled_peg, settled_socket)
        actions = np.empty((episode_len, 14))
        rewards = np.empty(episode_len, dtype=np.int64)
        for t in range(episode_len):
            if t == self.T_LIFT:
                self.plan_insert(plans, episode_len)
            openings = []
            for arm, wps in enumerate(plans):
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
        self.scene = SceneIndex(model)
        self._arm_ctrl = np.array([[actuator_of(model, f"{a}/{j}") for j in ARM_JOINTS] for a in ARMS])
        self._finger_ctrl = np.array([[actuator_of(model, f"{a}/{f}") for f in FINGERS] for a in ARMS])
        self.stages = ContactStages(model)
        return model, data

    def _initialize(self, rng: np.random.Generator) -> None:
        peg, socket = sample_object_positions(rng)
        self.scene.set_reset_pose(self.data, peg, socket)
        # Hold the reset pose until the first action arrives.
        self._apply_action(self.scene.qpos14(self.data))

    def set_objects(self, peg: np.ndarray, socket: np.ndarray) -> None:
        """Put the peg and socket at poses (3,) xyz or (7,) xyz + wxyz, at rest, and recompute contacts."""
        sc = self.scene
        for adr, dof, pose in ((sc.peg_qpos, sc.peg_dof, peg), (sc.socket_qpos, sc.socket_dof, socket)):
            pose = np.asarray(pose, dtype=np.float64)
            if pose.shape not in ((3,), (7,)):
                raise TaskError(f"object pose of shape {pose.shape}; expected (3,) or (7,)")
            self.data.qpos[adr:adr + 7] = pose if pose.shape == (7,) else (*pose, 1.0, 0.0, 0.0, 0.0)
            self.data.qvel[dof:dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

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


def measure_expert(seeds: range, progress: bool = True) -> dict:
    """Replay the expert of every seed in the joint-controlled task; success rate and stage fractions.

    Returns a dict: ``success_rate``, ``stage_fractions`` (stage name -> fraction of episodes whose
    maximum reward reached it), ``failed_seeds``, ``unstable_seeds``, ``expert_s`` and ``replay_s``
    (mean seconds per episode), ``steps_per_s`` (control steps/s of the replay, no rendering).
    """
    import time

    from tqdm import tqdm

    task = InsertionTask()
    max_rewards, failed, unstable, expert_s, replay_s = [], [], [], 0.0, 0.0
    bar = tqdm(seeds, desc="insertion expert", disable=not progress)
    for seed in bar:
        t0 = time.perf_counter()
        actions = task.expert_actions(seed)
        t1 = time.perf_counter()
        task.reset(seed)
        best = 0
        for action in actions:
            best = max(best, int(task.step(action).reward))
        replay_s += time.perf_counter() - t1
        expert_s += t1 - t0
        if task.unstable():
            unstable.append(seed)
        if best < task.max_reward:
            failed.append(seed)
        max_rewards.append(best)
        bar.set_postfix(success=f"{1 - len(failed) / len(max_rewards):.0%}")
    rewards = np.array(max_rewards)
    return {
        "episodes": len(rewards),
        "success_rate": float((rewards >= task.max_reward).mean()),
        "stage_fractions": {
            name: float((rewards >= k).mean()) for k, name in enumerate(task.reward_stages, 1)
        },
        "failed_seeds": failed,
        "unstable_seeds": unstable,
        "expert_s": expert_s / len(rewards),
        "replay_s": replay_s / len(rewards),
        "steps_per_s": len(rewards) * task.episode_len / replay_s,
    }


if __name__ == "__main__":
    import argparse
    import json

    parser = argparse.ArgumentParser(description="Measure the insertion expert's joint-space replay.")
    parser.add_argument("--seeds", type=int, default=50, help="seeds 0..N-1 (default 50)")
    parser.add_argument("--first-seed", type=int, default=0)
    args = parser.parse_args()
    print(json.dumps(measure_expert(range(args.first_seed, args.first_seed + args.seeds)), indent=2))
