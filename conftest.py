"""Root pytest configuration: keep the suite light on the 2-core machines it runs on."""

import os

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")

import torch  # noqa: E402

import maeselect  # noqa: E402,F401  (MUJOCO_GL before mujoco)

# Tiny test models run far slower with 2 threads than 1 on these 2-core machines.
torch.set_num_threads(1)
