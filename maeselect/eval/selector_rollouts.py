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
of an episode's last query never takes effect, so it is left out. With a ``floor`` f > 0 the draws
come from ``(1 - V f) softmax + f``, so every camera keeps being tried (a selector that settles
on one camera early never learns where the other pays), and ``p_psi`` above is that mixture. At
run time the trained selector acts by argmax, as any MAE-Select policy.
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


def policy_gradient_loss(
    selector: nn.Module, traces: Sequence[Trace], advantages: torch.Tensor, floor: float = 0.0
) -> torch.Tensor:
    """L_psi (module docstring) for ``traces`` with one advantage each ((E,) tensor), drawn with
    ``floor``."""
    rows = [
        (i, c, a, v)
        for i, t in enumerate(traces)
        for c, a, v in zip(t.contexts, t.chunks, t.choices, strict=True)
    ]
    if not rows:
        return torch.zeros((), requires_grad=True)
    device = next(selector.parameters()).device
    context = torch.cat([r[1] for r in rows]).to(device)
    chunk = torch.cat([r[2] for r in rows]).to(device)
    choice = torch.tensor([r[3] for r in rows], device=device)
    adv = advantages.to(device)[torch.tensor([r[0] for r in rows], device=device)]
    logp = draw_probs(selector(context, chunk), floor).log().gather(1, choice[:, None])[:, 0]
    return -(adv * logp).sum() / len(traces)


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
) -> list[dict]:
    """Train ``policy``'s selector in place from closed-loop episodes of ``task``.

    Args:
        policy: a MAE-Select :class:`~maeselect.policy.CheckpointPolicy` (not in training).
        seeds: initial states to train on, ``seeds_per_update`` per update, each run ``runs``
            times; they must differ from the demonstrations' and the evaluation's seeds.
        lr: Adam's step size for psi.
        floor: every camera's least probability in a draw (see the module docstring).
        seed: seeds the camera draws.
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
            traces, returns, successes = [], [], 0
            for s in group:
                for _ in range(runs):
                    draw.trace = Trace()
                    record, _ = run_episode(policy, task, s)
                    trace = draw.trace
                    # The last query's choice never takes effect.
                    traces.append(Trace(trace.contexts[:-1], trace.chunks[:-1], trace.choices[:-1]))
                    returns.append(float(record.max_reward))
                    successes += bool(record.success)
            r = torch.tensor(returns).view(len(group), runs)
            adv = leave_one_out(r).flatten() / (r.std() + 1e-6)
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
