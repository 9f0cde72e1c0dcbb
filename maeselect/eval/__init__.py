"""Closed-loop evaluation with active view selection (issue 6).

- :func:`~maeselect.eval.rollout.evaluate`: roll a :class:`~maeselect.contract.Policy` out on fixed
  seeds, rendering only the camera(s) it asks for; writes eval.json, views.png and videos.
- :class:`~maeselect.eval.expert_policy.ExpertPolicy`: the scripted expert behind the same protocol.
- :mod:`~maeselect.eval.report`: Wilson intervals, stage fractions, view counts.
- ``python cli.py eval ...`` (:mod:`~maeselect.eval.cli`), ``python cli.py table ...``
  (:mod:`~maeselect.eval.table`), and :class:`~maeselect.eval.callback.EvalCallback` for training.

Nothing here imports torch or Lightning at import time except the callback module.
"""

from maeselect.eval.expert_policy import ExpertPolicy
from maeselect.eval.report import wilson_interval
from maeselect.eval.rollout import (
    EvalError,
    check_compatible,
    check_seeds,
    evaluate,
    parse_views,
    run_episode,
)

__all__ = [
    "EvalError",
    "ExpertPolicy",
    "check_compatible",
    "check_seeds",
    "evaluate",
    "parse_views",
    "run_episode",
    "wilson_interval",
]
