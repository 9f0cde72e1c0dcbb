"""maeselect: active viewpoint selection (MAE-Select) for visuomotor imitation learning.

Importing the package selects a headless OpenGL backend for MuJoCo before MuJoCo is first
imported: ``MUJOCO_GL=egl`` unless the user already set it (``osmesa`` is the documented
fallback when EGL cannot initialise). ``PYOPENGL_PLATFORM`` is kept consistent with it.
"""

import os

if "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = "egl"
if "PYOPENGL_PLATFORM" not in os.environ and os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    os.environ["PYOPENGL_PLATFORM"] = os.environ["MUJOCO_GL"]

__version__ = "0.1.0"
