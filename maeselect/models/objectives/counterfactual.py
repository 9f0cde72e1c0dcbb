"""Counterfactual selector objective: compare every camera's next-chunk loss, exactly.

With two or three cameras the question the straight-through estimator approximates to first order
can be answered outright: the next chunk's action loss under each camera,

    L^v = L_action(t+T | C^v_{t+T}),   v = 1..V,

computed with common random numbers (the same diffusion noise and step, or the same CVAE latent,
for every camera of a sample), so ``L^v - L^c`` is the camera's effect and not the noise's. psi is
trained toward the cameras with the lower loss by cross-entropy to a target distribution:

- ``tau: 0`` (default): the one-hot argmin (the selector then learns P(v is best | C_t, a_t));
- ``tau > 0``: ``softmax(-L / tau)``.

The target and the losses carry no gradient to psi's input: psi learns from this cross-entropy
only, and its input C_t is detached, so nothing of it reaches phi or theta.

theta (and phi, when it trains) learns L_action(t+T) on

- ``train_views: chosen``: the camera the selector (with its exploration options) chose, as
  Algorithm 1 does; or
- ``train_views: all``: the mean over every camera, which trains one policy for every view.

Cost: V decoder passes on chunk t+T instead of one, and V contexts (cheap with a cached MV-MAE).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from maeselect.models.objectives.base import Exploration, NextChunk, Selection, ViewObjective

TRAIN_VIEWS = ("chosen", "all")


class Counterfactual(ViewObjective):
    """Train psi by cross-entropy to the per-camera loss ranking (see the module docstring).

    Args:
        tau: target temperature; 0 = one-hot argmin.
        train_views: ``chosen`` | ``all``: which cameras' L_action(t+T) trains theta.
    """

    name = "counterfactual"

    def __init__(self, tau: float = 0.0, train_views: str = "chosen"):
        if tau < 0:
            raise ValueError(f"counterfactual: tau must be >= 0; got {tau}")
        if train_views not in TRAIN_VIEWS:
            raise ValueError(
                f"counterfactual: train_views must be one of {', '.join(TRAIN_VIEWS)}; got {train_views!r}"
            )
        self.tau = tau
        self.train_views = train_views

    def camera_losses(
        self, decoder, candidates: torch.Tensor, nxt: NextChunk, seed: int | None = None
    ) -> torch.Tensor:
        """L^v per sample (B, V), one decoder pass per camera with the same random numbers (drawn from
        ``seed``; default a seed from the global RNG, so seed_everything holds)."""
        b, v = candidates.shape[:2]
        if seed is None:
            seed = int(torch.randint(0, 2**62, (1,)).item())
        losses = []
        for view in range(v):
            g = torch.Generator().manual_seed(seed)
            seen = torch.full((b,), view, dtype=torch.long, device=candidates.device)
            loss, _ = decoder.loss(
                candidates[:, view], nxt.qpos, nxt.actions, nxt.is_pad, generator=g, reduction="none",
                view=seen,
            )
            losses.append(loss)
        return torch.stack(losses, dim=1)

    def target(self, losses: torch.Tensor) -> torch.Tensor:
        """The selector's target distribution (B, V) from the per-camera losses (no gradient)."""
        losses = losses.detach()
        if self.tau == 0:
            return F.one_hot(losses.argmin(dim=1), losses.shape[1]).to(losses.dtype)
        return F.softmax(-losses / self.tau, dim=1)

    def __call__(self, selector, decoder, context, actions, nxt: NextChunk, explore: Exploration, training):
        logits = selector(context.detach(), actions)
        _, probs, choice = explore.choose(logits, training)
        losses = self.camera_losses(decoder, nxt.contexts(), nxt)  # (B, V)
        target = self.target(losses)
        selector_loss = -(target * F.log_softmax(logits / explore.temperature, dim=-1)).sum(-1).mean()
        if self.train_views == "all":
            next_action = losses.mean()
        else:
            next_action = losses.gather(1, choice[:, None]).mean()
        best = losses.detach().argmin(dim=1)
        logs = {
            "agree_with_best": (choice == best).float().mean(),
            "loss_gap": (losses.detach().max(dim=1).values - losses.detach().min(dim=1).values).mean(),
            "oracle_next_action": losses.detach().min(dim=1).values.mean(),
        }
        return Selection(next_action, choice.detach(), selector_loss, logs)
