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


def check_objective_fits(
    objective: ViewObjective, frozen: bool, phi_views: list[str] | None, stage_two_at: float
) -> None:
    """Refuse the pixel-space estimator where its gradient to psi cannot flow: through a frozen MV-MAE
    (``freeze_mae``), or through the detached contexts of ``phi_views`` in stage two."""
    if not objective.needs_images:
        return
    if frozen:
        raise ValueError(
            "model.init_args.freeze_mae: true with the pixel-space straight-through estimator would "
            "give the selector no gradient (no backward through a frozen MV-MAE): set "
            "model.init_args.objective_args: {space: context}, or use objective: counterfactual"
        )
    if phi_views is not None and stage_two_at < 1.0:
        # Its signal to psi runs through phi's forward on y . O; a detached context would cut it.
        raise ValueError(
            "model.init_args.phi_views cannot be combined with the pixel-space straight-through "
            "estimator in stage two: set stage_two_at: 1.0, objective_args: {space: context}, or "
            "objective: counterfactual"
        )


__all__ = [
    "OBJECTIVES",
    "Counterfactual",
    "Exploration",
    "NextChunk",
    "Selection",
    "StraightThrough",
    "ViewObjective",
    "build_objective",
    "check_objective_fits",
]
