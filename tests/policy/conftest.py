"""Fixtures of the policy tests; tiny parts live in policy_parts.py."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(autouse=True)
def _quiet_fresh_mae_warning():
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="MV-MAE is freshly initialised")
        yield
