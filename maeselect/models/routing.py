"""Routing a batch by camera: which view each sample is seen from, and which module sees it.

The policy module's steps see each sample from one camera (:func:`one_view`: MAE-Select's drawn or
chosen view), from every camera at once (:func:`every_view`: the counterfactual comparison,
``chunk_t_views: all``) or from a fixed-view baseline's cameras (:func:`fixed_views`); a sample
whose camera's losses may not train phi (``phi_views``) gets a detached context (:func:`phi_sees`).

``PerViewDecoder`` and ``PerViewObservation`` hold one module per camera and send sample i to
``modules[view[i]]``. Both group the batch the same way, here, so that a batch of one camera
(the counterfactual objective's passes, evaluation with a fixed camera) runs the module on the
whole batch unchanged, and every other batch runs each module once on its own rows
(:func:`camera_groups`), then puts the rows' results back in batch order (:func:`in_batch_order`).
"""

from __future__ import annotations

import torch
from torch import nn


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


CHUNK_T_VIEWS = ("drawn", "all")


def resolve_views(
    cameras: list[str],
    views: list[str] | None,
    selecting: bool,
    phi_views: list[str] | None,
    chunk_t_views: str,
    one_camera_options: dict[str, bool],
) -> list[str] | None:
    """The fixed cameras a policy sees (``views``; None with a selector, which chooses among all
    ``cameras``; every camera for a baseline that names none), after checking the options that say
    which cameras a sample is seen from. ``one_camera_options``: option name -> on, for the options
    that need one camera a sample (``decoder_per_view``, ``phi_per_view``). Errors name the option."""
    if not cameras:
        raise ValueError("model.init_args.cameras is empty: set data.cameras (linked into the model)")
    if selecting and views is not None:
        raise ValueError(
            "model.init_args.views must be null with a selector: MAE-Select chooses among all cameras"
        )
    if not selecting and views is None:
        views = list(cameras)
    unknown = [v for v in views or [] if v not in cameras]
    if unknown:
        raise ValueError(f"model.init_args.views {unknown} are not among data.cameras {cameras}")
    if chunk_t_views not in CHUNK_T_VIEWS:
        raise ValueError(
            f"model.init_args.chunk_t_views must be one of {', '.join(CHUNK_T_VIEWS)}; got {chunk_t_views!r}"
        )
    if chunk_t_views != "drawn" and not selecting:
        raise ValueError(
            "model.init_args.chunk_t_views applies to a policy with a selector; a fixed-view baseline "
            f"sees its views {views} on every sample: leave it at 'drawn'"
        )
    if phi_views is not None and (not phi_views or any(v not in cameras for v in phi_views)):
        raise ValueError(
            f"model.init_args.phi_views {list(phi_views)} must name some of data.cameras {cameras}"
        )
    for option, on in one_camera_options.items():
        if on and views is not None and len(views) != 1:
            raise ValueError(
                f"model.init_args.{option} needs one camera a sample (MAE-Select, or one fixed "
                f"view); model.init_args.views is {views}"
            )
    return views


# -- which view each sample's context is computed from (the policy module's steps) -----------------
def to_float(images: torch.Tensor) -> torch.Tensor:
    """uint8 images (any shape) -> float in [0, 1] on their device (images travel as uint8)."""
    return images.float().div_(255.0) if images.dtype == torch.uint8 else images


def seen_camera(view_ids: torch.Tensor) -> torch.Tensor | None:
    """The decoder's ``view`` for ``view_ids`` (B, n): each sample's camera (B,) when it sees one,
    None when it sees several at once."""
    return view_ids[:, 0] if view_ids.shape[1] == 1 else None


def frame_keys(episode: torch.Tensor, t: torch.Tensor, hidden: torch.Tensor) -> torch.Tensor:
    """(B,) int64 ids of the frames at time ``t`` (B,) of ``episode`` (B,), qpos ``hidden`` (B,) bool or
    not: the keys of a context cache (two samples share one only when they show the same frame)."""
    return (episode.long() * 2**32 + t.long()) * 2 + hidden.long()


def phi_sees(context: torch.Tensor, view: torch.Tensor, phi_cameras: torch.Tensor | None) -> torch.Tensor:
    """``context`` (B, ...) with the samples whose camera ``view`` (B,) is off in ``phi_cameras`` (V,)
    bool detached, so their action loss trains the decoder but not phi (``phi_views``, a diagnostic).
    ``phi_cameras`` None (the paper): every camera's loss reaches phi, and no device sync per step."""
    if phi_cameras is None:
        return context
    keep = phi_cameras[view].view(-1, *[1] * (context.dim() - 1))
    return torch.where(keep, context, context.detach())


def one_view(
    observation: nn.Module,
    raw: torch.Tensor,
    view: torch.Tensor,
    qpos: torch.Tensor,
    keys: torch.Tensor | None,
    phi_cameras: torch.Tensor | None = None,
) -> torch.Tensor:
    """Each sample's context (B, N, D) from its camera ``view`` (B,) of ``raw`` (B, V, 3, H, W) uint8,
    with qpos (B, S); ``keys``: (B,) context-cache ids or None; ``phi_cameras``: see :func:`phi_sees`."""
    arange = torch.arange(raw.shape[0], device=raw.device)
    seen = observation(to_float(raw[arange, view]).unsqueeze(1), view[:, None], qpos, keys=keys)
    return phi_sees(seen, view, phi_cameras)


def every_view(
    observation: nn.Module,
    raw: torch.Tensor,
    qpos: torch.Tensor,
    keys: torch.Tensor | None,
    phi_cameras: torch.Tensor | None = None,
) -> torch.Tensor:
    """Each camera's context (B, V, N, D) of ``raw`` (B, V, 3, H, W) uint8 with qpos (B, S), in one
    encoder call: (B*V, 1, ...) camera-minor, back to (B, V, ...)."""
    b, v = raw.shape[:2]
    views = to_float(raw.reshape(b * v, 1, *raw.shape[2:]))
    ids = torch.arange(v, device=raw.device).repeat(b)
    keys_v = keys.repeat_interleave(v, 0) if keys is not None else None
    out = observation(views, ids[:, None], qpos.repeat_interleave(v, 0), keys=keys_v)
    out = phi_sees(out, ids, phi_cameras)
    return out.reshape(b, v, *out.shape[1:])


def fixed_views(
    observation: nn.Module,
    raw: torch.Tensor,
    view_ids: torch.Tensor,
    qpos: torch.Tensor,
    keys: torch.Tensor | None,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """A fixed-view baseline's context (B, N, D) from its cameras ``view_ids`` (n,) of ``raw``
    (B, V, 3, H, W) uint8, and the decoder's ``view`` for it (:func:`seen_camera`)."""
    ids = view_ids.expand(raw.shape[0], -1)
    return observation(to_float(raw[:, view_ids]), ids, qpos, keys=keys), seen_camera(ids)


def mean_over_views(
    decoder: nn.Module, every: torch.Tensor, qpos: torch.Tensor, actions: torch.Tensor, is_pad: torch.Tensor
) -> tuple[torch.Tensor, dict]:
    """L_action of one chunk averaged over cameras, and the decoder's logs averaged likewise.

    every: (B, V, N, D) each camera's context (:func:`every_view`); qpos (B, S), actions (B, T, A),
    is_pad (B, T) normalised. Each camera's pass tells the decoder its camera (``view``).
    """
    b, v = every.shape[:2]
    losses, logs = [], {}
    for view in range(v):
        seen = torch.full((b,), view, dtype=torch.long, device=every.device)
        loss, one = decoder.loss(every[:, view], qpos, actions, is_pad, view=seen)
        losses.append(loss)
        for k, x in one.items():
            logs[k] = logs.get(k, 0.0) + x / v
    return torch.stack(losses).mean(), logs
