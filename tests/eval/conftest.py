"""Fixtures of the evaluation tests: the tiny real MuJoCo task of tests/sim, registered as ``tiny``."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

SIM_TESTS = Path(__file__).resolve().parents[1] / "sim"
if str(SIM_TESTS) not in sys.path:
    sys.path.insert(0, str(SIM_TESTS))


@pytest.fixture
def tiny(monkeypatch):
    """Register tests/sim/tiny_task.py's pusher task as ``tiny`` (60 steps, cameras top/side/front).

    Its expert fails on every seed with seed % 4 == 3 (it stops short), so success rates are known.
    """
    from maeselect.sim import registry

    monkeypatch.setitem(registry.TASKS, "tiny", "tiny_task:TinyTask")
    return "tiny"
