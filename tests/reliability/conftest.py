"""Fixtures of the reliability tests: real collected demonstrations, a trained tiny policy checkpoint,
and the tiny MuJoCo task of tests/sim registered as ``tiny``."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
for extra in (HERE, HERE.parent / "sim"):
    if str(extra) not in sys.path:
        sys.path.insert(0, str(extra))


@pytest.fixture(autouse=True)
def _quiet_fresh_mae_warning():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="MV-MAE is freshly initialised")
        yield


@pytest.fixture(scope="session")
def bin40(tmp_path_factory) -> Path:
    """Three box_in_bin demonstrations rendered at 40 px (cropped to 32 by the tests' data modules)."""
    from rel_parts import FRAME

    from maeselect.sim.collect import collect

    out = tmp_path_factory.mktemp("bin40")
    collect("box_in_bin", out, episodes=3, cameras=["top", "left"], image_size=FRAME, seed=0, workers=1,
            progress=False)
    return out


@pytest.fixture(scope="session")
def policy_ckpt(bin40, tmp_path_factory) -> Path:
    """A MAE-Select checkpoint trained for one short epoch on ``bin40`` (saved by ModelCheckpoint)."""
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint
    from rel_parts import datamodule, tiny_policy_module, trainer

    root = tmp_path_factory.mktemp("policy")
    L.seed_everything(0)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="MV-MAE is freshly initialised")
        ckpt = ModelCheckpoint(dirpath=root / "ck", save_last=True)
        trainer(root, 1, [ckpt], limit_train_batches=2).fit(tiny_policy_module(), datamodule(bin40))
    return root / "ck" / "last.ckpt"


@pytest.fixture
def tiny(monkeypatch) -> str:
    """tests/sim/tiny_task.py's pusher task as ``tiny`` (60 steps; its expert fails when seed % 4 == 3)."""
    from maeselect.sim import registry

    monkeypatch.setitem(registry.TASKS, "tiny", "tiny_task:TinyTask")
    return "tiny"
