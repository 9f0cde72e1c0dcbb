"""Fixtures for the simulation tests: the tiny MuJoCo task and a reference collection of it.

``tests/sim`` is put on ``sys.path`` so that ``tiny_task`` imports by that name here, in spawned
collection workers (which inherit ``sys.path``) and in subprocesses given ``TINY_PATH``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

TINY_PATH = str(Path(__file__).resolve().parent)
if TINY_PATH not in sys.path:
    sys.path.insert(0, TINY_PATH)

from tiny_task import TINY_EPISODES, TINY_SIZE, TINY_TASKS  # noqa: E402


def register_tiny(mp: pytest.MonkeyPatch) -> None:
    from maeselect.sim import registry

    for task_id, spec in TINY_TASKS.items():
        mp.setitem(registry.TASKS, task_id, spec)


@pytest.fixture
def tiny(monkeypatch: pytest.MonkeyPatch) -> str:
    """Register the tiny tasks in the registry for one test; returns the task id ``"tiny"``."""
    register_tiny(monkeypatch)
    return "tiny"


@pytest.fixture(scope="session")
def tiny_reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted workers=1 collection of TINY_EPISODES tiny episodes at 16 px (read only)."""
    from maeselect.sim.collect import collect

    out = tmp_path_factory.mktemp("tiny_reference")
    with pytest.MonkeyPatch.context() as mp:
        register_tiny(mp)
        collect("tiny", out, TINY_EPISODES, image_size=TINY_SIZE, workers=1, progress=False)
    return out
