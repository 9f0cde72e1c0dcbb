"""Stage three (not the paper's): the selector psi learns from closed-loop episodes.

Why: the imitation loss on demonstrations cannot see a failure that happens only in closed loop.
On ``box_in_bin_disturbance`` the next chunk's loss favours the ``left`` camera after the lift,
yet switching to ``top`` after the grasp lifts the box far more often (BENCHMARKS.md, "Camera
schedules"). So here psi is trained on what the episode achieved, with the policy's phi (MV-MAE)
and theta (decoder) fixed.

The estimator is REINFORCE with a leave-one-out baseline (RLOO). Each seed is rolled out ``K``
times; after the first chunk (a uniformly random camera, as at inference) every next camera is
drawn from ``softmax(pi_psi(C_t, a_hat))``, where ``a_hat`` is the chunk the policy just predicted.
Run ``k`` of a seed gets the advantage

    A_k = R_k - mean_{j != k} R_j,        R = the highest task stage reached (``task.reward()``),

so the initial state's difficulty cancels (the runs of a seed also share the decoder's noise,
since ``reset(seed)`` re-seeds the policy: they differ by the cameras drawn), and psi's loss is

    L_psi = -(1 / E) sum_episodes sum_chunks A_episode log p_psi(v_chunk | C, a_hat),

divided by the returns' standard deviation in the update (E: episodes in the update). The choice
of an episode's last query never takes effect, so it is left out.

With ``credit="after"`` a choice is credited only with what the episode gained after it: the
choice at query k (which camera sees chunk k + 1) gets ``G_k = R - s_{k+1}``, where ``s_{k+1}`` is
the stage reached before query k + 1, and its baseline is the mean ``G_k`` of the seed's other runs
at the same query (0 for a run that had ended). A camera chosen after the grasp is then judged by
the lift and the placing alone, not by a reach that happened before it.

With a ``floor`` f > 0 the draws come from ``(1 - V f) softmax + f``, so every camera keeps
being tried (a selector that settles on one camera early never learns where the other pays), and
``p_psi`` above is that mixture. At run time the trained selector acts by argmax, as any
MAE-Select policy.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from maeselect.eval.rollout import run_episode
from maeselect.models.ema import _key
from maeselect.sim.base import Task


def leave_one_out(returns: torch.Tensor) -> torch.Tensor:
    """RLOO advantages (S, K) from returns (S, K): each run against the mean of its seed's others."""
    s, k = returns.shape
    if k < 2:
        raise ValueError(f"leave_one_out needs at least 2 runs of each seed; got {k}")
    others = (returns.sum(1, keepdim=True) - returns) / (k - 1)
    return returns - others


@dataclass
class Trace:
    """The selector's inputs and draws of one episode: what its log-probabilities are recomputed from."""

    contexts: list[torch.Tensor] = field(default_factory=list)  # each (1, N, D)
    chunks: list[torch.Tensor] = field(default_factory=list)  # each (1, T, A), normalised
    choices: list[int] = field(default_factory=list)


def draw_probs(logits: torch.Tensor, floor: float = 0.0) -> torch.Tensor:
    """The draw's probabilities (B, V): ``(1 - V floor) softmax(logits) + floor``."""
    v = logits.shape[-1]
    if not 0.0 <= floor < 1.0 / v:
        raise ValueError(f"floor must be in [0, 1/{v}) for {v} cameras; got {floor}")
    return (1.0 - v * floor) * logits.softmax(-1) + floor


class SampledChoice:
    """``CheckpointPolicy.choose`` that draws the next camera from :func:`draw_probs` and keeps a
    :class:`Trace` of every draw."""

    def __init__(self, generator: torch.Generator, floor: float = 0.0):
        self.generator, self.floor = generator, floor
        self.trace = Trace()

    def __call__(self, context: torch.Tensor, chunk: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
        probs = draw_probs(logits, self.floor).cpu()
        choice = torch.multinomial(probs, 1, generator=self.generator)[:, 0]
        self.trace.contexts.append(context.detach().cpu())
        self.trace.chunks.append(chunk.detach().cpu())
        self.trace.choices.append(int(choice[0]))
        return choice.to(logits.device)


def after_each_choice(
    returns: Sequence[float], stages: Sequence[Sequence[float]], runs: int
) -> list[torch.Tensor]:
    """Per-choice RLOO advantages for ``credit="after"`` (module docstring).

    Args:
        returns: each episode's R, ``runs`` consecutive episodes per seed.
        stages: each episode's stage before every one of its credited choices' next query
            (``s_{k+1}`` for choice k), one list per episode.
    Returns:
        One (n_i,) tensor per episode: ``G_k`` minus the mean ``G_k`` of the seed's other runs.
    """
    if runs < 2 or len(returns) % runs:
        raise ValueError(
            f"after_each_choice: {len(returns)} episodes are not whole seeds of {runs} >= 2 runs"
        )
    out: list[torch.Tensor] = []
    for start in range(0, len(returns), runs):
        gains = [torch.tensor([returns[i] - s for s in stages[i]]) for i in range(start, start + runs)]
        longest = max(len(g) for g in gains)
        padded = torch.stack([torch.cat([g, g.new_zeros(longest - len(g))]) for g in gains])  # (K, L)
        adv = leave_one_out(padded.T).T if longest else padded
        out += [adv[k, : len(g)] for k, g in enumerate(gains)]
    return out


def policy_gradient_loss(
    selector: nn.Module,
    traces: Sequence[Trace],
    advantages: torch.Tensor | Sequence[torch.Tensor],
    floor: float = 0.0,
) -> torch.Tensor:
    """L_psi (module docstring) for ``traces`` drawn with ``floor``: ``advantages`` is one per trace
    ((E,) tensor), or one per choice (a (n_i,) tensor per trace)."""
    if isinstance(advantages, torch.Tensor):
        advantages = [advantages[i].expand(len(t.choices)) for i, t in enumerate(traces)]
    rows = [
        (adv, c, a, v)
        for t, per in zip(traces, advantages, strict=True)
        for adv, c, a, v in zip(per.tolist(), t.contexts, t.chunks, t.choices, strict=True)
    ]
    if not rows:
        return torch.zeros((), requires_grad=True)
    device = next(selector.parameters()).device
    context = torch.cat([r[1] for r in rows]).to(device)
    chunk = torch.cat([r[2] for r in rows]).to(device)
    choice = torch.tensor([r[3] for r in rows], device=device)
    adv = torch.tensor([r[0] for r in rows], device=device)
    logp = draw_probs(selector(context, chunk), floor).log().gather(1, choice[:, None])[:, 0]
    return -(adv * logp).sum() / len(traces)


CREDITS = ("episode", "after")


def train_selector(
    policy,
    task: Task,
    seeds: Sequence[int],
    runs: int = 4,
    seeds_per_update: int = 4,
    lr: float = 1e-3,
    floor: float = 0.0,
    seed: int = 0,
    on_update: Callable[[dict], None] | None = None,
    credit: str = "episode",
) -> list[dict]:
    """Train ``policy``'s selector in place from closed-loop episodes of ``task``.

    Args:
        policy: a MAE-Select :class:`~maeselect.policy.CheckpointPolicy` (not in training).
        seeds: initial states to train on, ``seeds_per_update`` per update, each run ``runs``
            times; they must differ from the demonstrations' and the evaluation's seeds.
        lr: Adam's step size for psi.
        floor: every camera's least probability in a draw (see the module docstring).
        seed: seeds the camera draws.
        credit: ``episode`` (each choice gets its episode's advantage) or ``after`` (what the
            episode gained after the choice; see the module docstring).
        on_update: called with each update's summary (to write it down as it comes).
    Returns:
        One summary per update: ``update``, ``seeds``, ``mean_return``, ``successes``,
        ``episodes``, ``view_share`` (the draws' share of each camera) and ``loss``.
    """
    if not getattr(policy, "selecting", False):
        raise ValueError(
            "train_selector needs a view-selecting policy (MAE-Select); this one has fixed views"
        )
    if runs < 2:
        raise ValueError(
            f"train_selector: runs must be >= 2 (the baseline is the seed's other runs); got {runs}"
        )
    if credit not in CREDITS:
        raise ValueError(f"train_selector: credit must be one of {list(CREDITS)}; got {credit!r}")
    train = set(getattr(policy, "train_seeds", None) or [])
    if train & set(seeds):
        raise ValueError(f"train_selector: seeds {sorted(train & set(seeds))[:5]} are demonstration seeds")
    selector = policy.module.selector
    selector.requires_grad_(True)
    optimizer = torch.optim.Adam(selector.parameters(), lr=lr)
    draw = SampledChoice(torch.Generator().manual_seed(seed), floor)
    history: list[dict] = []
    policy.choose = draw
    try:
        for u, start in enumerate(range(0, len(seeds), seeds_per_update)):
            group = list(seeds[start : start + seeds_per_update])
            traces, returns, stages, successes = [], [], [], 0
            for s in group:
                for _ in range(runs):
                    draw.trace = Trace()
                    record, _ = run_episode(policy, task, s)
                    trace = draw.trace
                    # The last query's choice never takes effect.
                    traces.append(Trace(trace.contexts[:-1], trace.chunks[:-1], trace.choices[:-1]))
                    returns.append(float(record.max_reward))
                    # Choice k sets the camera of chunk k + 1: what it earns starts at that query.
                    stages.append([float(x) for x in record.chunk_stages[1 : len(trace.choices)]])
                    successes += bool(record.success)
            r = torch.tensor(returns).view(len(group), runs)
            scale = r.std() + 1e-6
            if credit == "episode":
                adv = leave_one_out(r).flatten() / scale
            else:
                adv = [a / scale for a in after_each_choice(returns, stages, runs)]
            loss = policy_gradient_loss(selector, traces, adv, floor)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            draws = np.bincount([c for t in traces for c in t.choices], minlength=len(policy.cameras))
            summary = {
                "update": u,
                "seeds": group,
                "episodes": len(returns),
                "mean_return": round(float(r.mean()), 4),
                "successes": successes,
                "view_share": {
                    cam: round(float(n / max(1, draws.sum())), 4)
                    for cam, n in zip(policy.cameras, draws, strict=True)
                },
                "loss": round(float(loss.detach()), 6),
            }
            history.append(summary)
            if on_update is not None:
                on_update(summary)
    finally:
        policy.choose = None
        selector.requires_grad_(False)
    return history


def save_with_selector(src: str | Path, dst: str | Path, module, notes: dict) -> Path:
    """Copy checkpoint ``src`` to ``dst`` with ``module``'s selector weights as the policy's and its
    EMA's selector (loading copies the EMA weights in, so both must hold them), and ``notes`` under
    ``ckpt["maeselect"]["selector_rollouts"]``. Written to a temporary file, then renamed."""
    ckpt = torch.load(src, map_location="cpu", weights_only=False)
    state = ckpt["state_dict"]
    selector = module.selector
    # The EMA's names are those of networks() (observation, decoder, selector), by position.
    index = next(i for i, m in enumerate(module.networks()) if m is selector)
    for name, value in selector.state_dict().items():
        key = f"selector.{name}"
        if key not in state:
            raise KeyError(f"{src} has no {key}: not the checkpoint this selector came from")
        state[key] = value.detach().cpu().clone()
        ema = f"ema.{_key(f'{index}.{name}')}"
        if ema in state:
            state[ema] = value.detach().cpu().clone()
    ckpt.setdefault("maeselect", {})["selector_rollouts"] = notes
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".tmp")
    torch.save(ckpt, tmp)
    tmp.replace(dst)
    return dst
