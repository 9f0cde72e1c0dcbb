"""Routing a batch by camera: the samples each per-camera module (decoder or phi) sees.

``PerViewDecoder`` and ``PerViewObservation`` hold one module per camera and send sample i to
``modules[view[i]]``. Both group the batch the same way, here, so that a batch of one camera
(the counterfactual objective's passes, evaluation with a fixed camera) runs the module on the
whole batch unchanged, and every other batch runs each module once on its own rows
(:func:`camera_groups`), then puts the rows' results back in batch order (:func:`in_batch_order`).
"""

from __future__ import annotations

import torch


def camera_groups(
    view: torch.Tensor | None, b: int, n: int, who: str
) -> list[tuple[int, torch.Tensor | None]]:
    """``(camera, rows)`` for every camera present in ``view`` (B,) of indices in [0, n).

    ``rows`` is None when the whole batch has that camera. ``who`` names the caller in errors.
    """
    if view is None:
        raise ValueError(
            f"{who} needs the camera of every sample (view=(B,) indices): it routes each to that "
            "camera's module; a policy that sees several cameras at once cannot use it"
        )
    if view.shape != (b,):
        raise ValueError(f"{who}: view must be ({b},); got {tuple(view.shape)}")
    if b and (int(view.min()) < 0 or int(view.max()) >= n):
        raise ValueError(f"{who}: view indices must be in [0, {n}); got {view.tolist()}")
    present = torch.unique(view).tolist()
    if len(present) == 1:
        return [(int(present[0]), None)]
    return [(int(v), (view == v).nonzero(as_tuple=True)[0]) for v in present]


def in_batch_order(parts: list[tuple[torch.Tensor, torch.Tensor]], b: int) -> torch.Tensor:
    """(B, ...) from ``(rows, out)`` pairs that cover the batch: ``out`` (len(rows), ...) of rows."""
    first = parts[0][1]
    out = first.new_zeros(b, *first.shape[1:])
    for rows, part in parts:
        out = out.index_copy(0, rows, part)
    return out
