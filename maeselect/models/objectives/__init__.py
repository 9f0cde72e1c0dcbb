"""Selector objectives: how MAE-Select's viewpoint selector is trained (see :mod:`.base`).

- ``straight_through``: the paper's straight-through estimator, in pixel or context space.
- ``counterfactual``: the exact per-camera comparison of the next chunk's loss.
"""

from __future__ import annotations

from maeselect.models.objectives.base import Exploration, NextChunk, Selection, ViewObjective
from maeselect.models.objectives.counterfactual import Counterfactual
from maeselect.models.objectives.straight_through import StraightThrough

OBJECTIVES: dict[str, type[ViewObjective]] = {
    StraightThrough.name: StraightThrough,
    Counterfactual.name: Counterfactual,
}


def build_objective(name: str, options: dict | None = None) -> ViewObjective:
    """The objective ``name`` with its ``options`` (``model.init_args.objective`` / ``objective_args``)."""
    if name not in OBJECTIVES:
        raise ValueError(f"model.init_args.objective {name!r} is not one of {sorted(OBJECTIVES)}")
    import inspect

    cls = OBJECTIVES[name]
    valid = set(inspect.signature(cls.__init__).parameters) - {"self"}
    bad = sorted(set(options or {}) - valid)
    if bad:
        raise ValueError(
            f"unknown option(s) {bad} of objective {name!r} under model.init_args.objective_args; "
            f"valid: {sorted(valid)}"
        )
    return cls(**(options or {}))


__all__ = [
    "OBJECTIVES",
    "Counterfactual",
    "Exploration",
    "NextChunk",
    "Selection",
    "StraightThrough",
    "ViewObjective",
    "build_objective",
]
