"""The task interface every simulated task implements, and headless rendering.

A task owns one MuJoCo model/data pair driven by absolute joint-position actions. Its random
initial state comes only from the seed passed to :meth:`Task.reset`. Rendering uses one
``mujoco.Renderer`` per image size and one reused ``MjvCamera`` per camera, with shadows,
reflections and anti-aliasing off (the software renderer is 10-20x slower with them on), and
renders only the cameras asked for. GL contexts are freed at interpreter exit even when nobody calls
:meth:`Task.close` (see :meth:`Renderer._renderer`).
"""

from __future__ import annotations

import abc
import atexit
import os
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import maeselect  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

# isort: split
import mujoco
import numpy as np


class TaskError(ValueError):
    """Bad task input: unknown task id or camera, wrong action shape."""


@dataclass
class StepResult:
    """One control step: the new observation, the staged reward and the success flag."""

    obs: dict
    reward: float
    success: bool


def _preload_triton() -> None:
    """Load triton's native library before the first GL context exists.

    Both llvmpipe (the software EGL/osmesa driver) and triton bundle LLVM; loading triton *after*
    a context was made segfaults the process (seen with torch 2.14.1 + mujoco 3.8.1). Loading it
    first is harmless (0.3 s) and lets one process render and then import torch/timm/diffusers.
    Collection workers, which only render, skip it (``MAESELECT_SKIP_TRITON_PRELOAD=1``).
    """
    if os.environ.get("MAESELECT_SKIP_TRITON_PRELOAD") == "1":
        return
    try:
        import triton._C.libtriton  # noqa: F401
    except ImportError:
        pass


class Renderer:
    """Renders named cameras of a model at a given square size, reusing GL contexts and cameras.

    Args:
        model: the compiled MuJoCo model (its visual quality settings are lowered in place).
    """

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        model.vis.quality.shadowsize = 0
        model.vis.quality.offsamples = 0
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._cameras: dict[str, mujoco.MjvCamera] = {}
        self.renders = 0
        """Number of camera frames rendered since construction (evaluation counts these)."""
        self._closes_at_exit = False

    def _renderer(self, height: int, width: int, segmentation: bool = False) -> mujoco.Renderer:
        key = (height, width, segmentation)
        if key not in self._renderers:
            # The offscreen buffer must hold the largest frame; grow it before making the context.
            self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
            self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
            _preload_triton()
            r = mujoco.Renderer(self.model, height=height, width=width)
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
                r.scene.flags[flag] = False
            if segmentation:
                r.enable_segmentation_rendering()
            self._renderers[key] = r
            if not self._closes_at_exit:
                # mujoco terminates the EGL display in an atexit handler registered with the first
                # context; ours runs before it (LIFO) and frees the contexts, which would otherwise be
                # garbage-collected on a dead display and print EGLError tracebacks at the exit of any
                # script that never closed its task.
                ref = weakref.ref(self)
                atexit.register(lambda: (renderer := ref()) is not None and renderer.close())
                self._closes_at_exit = True
        return self._renderers[key]

    def _camera(self, name: str) -> mujoco.MjvCamera:
        if name not in self._cameras:
            cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if cam_id < 0:
                raise TaskError(f"camera {name!r} is not in the scene")
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = cam_id
            self._cameras[name] = cam
        return self._cameras[name]

    def render(self, data: mujoco.MjData, camera: str, height: int, width: int | None = None) -> np.ndarray:
        """Render ``camera`` (a scene camera name) as a (height, width, 3) uint8 array."""
        width = height if width is None else width
        r = self._renderer(height, width)
        r.update_scene(data, camera=self._camera(camera))
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
            r.scene.flags[flag] = False
        self.renders += 1
        return r.render().copy()

    def segment(self, data: mujoco.MjData, camera: str, height: int, width: int | None = None) -> np.ndarray:
        """The geom seen at each pixel of ``camera`` (a scene camera name): (height, width) int32 geom
        ids, -1 where no geom shows (sky, or a site or decoration).

        See-through geoms (alpha below 0.5, e.g. a glass panel) are left out: segmentation would
        draw them opaque, and they hide nothing in the colour frames a policy sees."""
        width = height if width is None else width
        r = self._renderer(height, width, segmentation=True)
        rgba = self.model.geom_rgba
        glass = np.flatnonzero(rgba[:, 3] < 0.5)
        alpha = rgba[glass, 3].copy()
        rgba[glass, 3] = 0.0  # MuJoCo adds no fully transparent geom to the scene
        try:
            r.update_scene(data, camera=self._camera(camera))
        finally:
            rgba[glass, 3] = alpha
        seg = r.render()
        return np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1).astype(np.int32)

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()


class Task(abc.ABC):
    """A simulated manipulation task with joint-position control.

    Subclasses set the class attributes and implement the abstract methods. ``cameras`` maps the
    public camera names (what datasets and configs use) to the scene's camera names.

    Observation dictionaries hold ``qpos`` (state_dim,), ``qvel`` (state_dim,) and ``images``
    (camera name -> (H, W, 3) uint8) for the cameras passed to :meth:`reset`/:meth:`step`.
    """

    task_id: str
    cameras: dict[str, str]
    """Public camera name -> scene camera name."""
    default_cameras: tuple[str, ...]
    """The two cameras the paper uses for this task."""
    action_dim: int
    state_dim: int
    fps: int = 50
    episode_len: int
    max_reward: int
    reward_stages: tuple[str, ...]
    """Names of reward stages 1..max_reward (stage 0 is 'nothing yet')."""

    def __init__(self) -> None:
        self.model, self.data = self._build()
        self.renderer = Renderer(self.model)
        self.physics_steps_per_control = max(1, round(1.0 / (self.fps * self.model.opt.timestep)))
        self._step = 0

    # -- to implement -------------------------------------------------------------------------
    @abc.abstractmethod
    def _build(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """Compile the joint-controlled scene."""

    @abc.abstractmethod
    def _initialize(self, rng: np.random.Generator) -> None:
        """Set the robot's reset pose and place the objects at random from ``rng`` (self.data)."""

    @abc.abstractmethod
    def get_qpos(self) -> np.ndarray:
        """Robot joint state (state_dim,), grippers normalised to [0 closed, 1 open]."""

    @abc.abstractmethod
    def get_qvel(self) -> np.ndarray:
        """Robot joint velocities (state_dim,)."""

    @abc.abstractmethod
    def _apply_action(self, action: np.ndarray) -> None:
        """Write the (action_dim,) absolute joint targets into ``self.data.ctrl``."""

    @abc.abstractmethod
    def reward(self) -> int:
        """The staged reward 0..max_reward of the current simulator state."""

    @abc.abstractmethod
    def expert_actions(self, seed: int) -> np.ndarray:
        """The scripted expert's joint-space plan for ``seed``: (episode_len, action_dim)."""

    # -- shared ---------------------------------------------------------------------------------
    def success(self) -> bool:
        """Task solved in the current state (from simulator state only, never pixels)."""
        return self.reward() >= self.max_reward

    def check_cameras(self, cameras) -> list[str]:
        """Validate public camera names; raise :class:`TaskError` listing the valid ones."""
        cameras = list(cameras)
        bad = [c for c in cameras if c not in self.cameras]
        if bad:
            raise TaskError(
                f"unknown camera(s) {bad} for task {self.task_id!r}; valid: {sorted(self.cameras)}"
            )
        return cameras

    def render(self, camera: str, size: int, width: int | None = None) -> np.ndarray:
        """Render public camera ``camera`` as a (size, width or size, 3) uint8 array."""
        self.check_cameras([camera])
        return self.renderer.render(self.data, self.cameras[camera], size, width)

    def body_pixels(self, camera: str, bodies: Sequence[str], size: int) -> list[int]:
        """Visible pixels of each of ``bodies`` (all geoms attached to each) in public camera
        ``camera`` now, from a (size, size) segmentation render: what occludes a body hides it."""
        self.check_cameras([camera])
        m = self.model
        try:
            body_ids = [m.body(b).id for b in bodies]
        except KeyError:
            names = [m.body(i).name for i in range(m.nbody)]
            bad = [b for b in bodies if b not in names]
            msg = f"no body {bad}: not in the scene of {self.task_id!r}; its bodies: {names}"
            raise TaskError(msg) from None
        ids = self.renderer.segment(self.data, self.cameras[camera], size)
        return [int(np.isin(ids, np.flatnonzero(m.geom_bodyid == i)).sum()) for i in body_ids]

    def observe(self, cameras=(), size: int = 96) -> dict:
        """Observation of the current state with frames of ``cameras`` only."""
        return {
            "qpos": self.get_qpos(),
            "qvel": self.get_qvel(),
            "images": {c: self.render(c, size) for c in cameras},
        }

    def reset(self, seed: int, cameras=(), size: int = 96) -> dict:
        """Reset to the initial state drawn from ``seed`` and observe ``cameras``."""
        self.check_cameras(cameras)
        mujoco.mj_resetData(self.model, self.data)
        self._initialize(np.random.default_rng(seed))
        mujoco.mj_forward(self.model, self.data)
        self._step = 0
        return self.observe(cameras, size)

    def step(self, action: np.ndarray, cameras=(), size: int = 96) -> StepResult:
        """Apply one control step (1 / fps seconds) of absolute joint targets ``action``."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.action_dim,):
            raise TaskError(
                f"action of shape {action.shape} for task {self.task_id!r}; expected ({self.action_dim},)"
            )
        self._apply_action(action)
        mujoco.mj_step(self.model, self.data, nstep=self.physics_steps_per_control)
        self._step += 1
        return StepResult(self.observe(cameras, size), float(self.reward()), self.success())

    def unstable(self) -> str | None:
        """A reason string when the simulation went unstable (NaN state, MuJoCo warnings), else None."""
        if not (np.isfinite(self.data.qpos).all() and np.isfinite(self.data.qvel).all()):
            return "NaN or inf in the simulator state"
        for w in (
            mujoco.mjtWarning.mjWARN_BADQACC,
            mujoco.mjtWarning.mjWARN_BADQPOS,
            mujoco.mjtWarning.mjWARN_BADQVEL,
            mujoco.mjtWarning.mjWARN_BADCTRL,
        ):
            if self.data.warning[w].number > 0:
                return f"MuJoCo warning {mujoco.mjtWarning(w).name}"
        return None

    def close(self) -> None:
        self.renderer.close()
