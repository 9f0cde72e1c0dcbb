"""The interface of a selector objective: how chunk t+T's view is chosen in training, and what trains psi.

Algorithm 1 fixes the rest of a training step (chunk t, L_action(t), L_MAE, the two stages). What
differs between ways of training the viewpoint selector pi_psi is steps 2-3: given C_t, the chunk
a_{t:t+T-1} and every camera of chunk t+T,

- which camera the next chunk is seen from (``choice``);
- the next chunk's action loss L_action(t+T) that enters L_total (it trains theta and phi);
- any loss that trains psi alone (``selector_loss``; none for the paper's straight-through
  estimator, whose gradient reaches psi through L_action(t+T) itself).

An objective is one file in this package plus its name in :data:`maeselect.models.objectives.OBJECTIVES`;
``PolicyModule`` calls whichever ``model.init_args.objective`` names.

Shapes: ``B`` batch, ``V`` cameras, ``N`` context tokens, ``D`` context width, ``T`` chunk, ``A``
action dim, ``S`` state dim.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import nn

from maeselect.models.decoders.base import ActionDecoder
from maeselect.models.routing import every_view, one_view, to_float
from maeselect.models.selector import ViewSelector, load_balance, straight_through, usage_entropy


@dataclass
class NextChunk:
    """Chunk t+T of a batch, and the ways to see it.

    Attributes:
        qpos: (B, S) normalised s_{t+T}.
        actions: (B, T, A) normalised a_{t+T:t+2T-1}; is_pad: (B, T) bool.
        images: (B, V, 3, H, W) float in [0, 1], every camera; None when the contexts are cached.
        encode: ``encode(views (B, 1, 3, H, W), view (B,)) -> (B, N, D)``: the observation encoder on
            one (possibly soft, straight-through) image per sample.
        contexts: ``contexts() -> (B, V, N, D)``: every camera's context C^v_{t+T}, computed once
            per call site (from the cache when there is one).
        context_of: ``context_of(view (B,)) -> (B, N, D)``: the context of one camera per sample.
    """

    qpos: torch.Tensor
    actions: torch.Tensor
    is_pad: torch.Tensor
    images: torch.Tensor | None
    encode: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    contexts: Callable[[], torch.Tensor]
    context_of: Callable[[torch.Tensor], torch.Tensor]

    @classmethod
    def seen_by(
        cls,
        observation: nn.Module,
        raw: torch.Tensor,
        qpos: torch.Tensor,
        actions: torch.Tensor,
        is_pad: torch.Tensor,
        keys: torch.Tensor | None,
        phi_cameras: torch.Tensor | None,
        with_images: bool,
    ) -> NextChunk:
        """Chunk t+T of ``raw`` (B, V, 3, H, W) uint8 as the encoder ``observation`` sees it; ``keys``
        (B,) context-cache ids or None, ``phi_cameras`` as :func:`~maeselect.models.routing.phi_sees`;
        ``with_images``: keep every camera's float images (a pixel-space objective needs them)."""

        def encode(views: torch.Tensor, view: torch.Tensor) -> torch.Tensor:
            return observation(views, view[:, None], qpos)

        def context_of(view: torch.Tensor) -> torch.Tensor:
            return one_view(observation, raw, view, qpos, keys, phi_cameras)

        def contexts() -> torch.Tensor:
            return every_view(observation, raw, qpos, keys, phi_cameras)

        images = to_float(raw) if with_images else None
        return cls(qpos, actions, is_pad, images, encode, contexts, context_of)


@dataclass
class Exploration:
    """How a choice is drawn from the selector's logits in training (all off: the paper's argmax)."""

    temperature: float = 1.0
    gumbel: bool = False
    epsilon: float = 0.0

    def choose(self, logits: torch.Tensor, training: bool):
        """``(y, probs, index)`` of :func:`maeselect.models.selector.straight_through`."""
        return straight_through(
            logits, temperature=self.temperature, gumbel=self.gumbel, epsilon=self.epsilon, training=training
        )


@dataclass
class Selection:
    """What an objective answers for one batch.

    Attributes:
        next_action: scalar L_action(t+T) as it enters L_total (weighted by lambda1 there).
        choice: (B,) long, the camera chunk t+T was seen from (for view-usage counts).
        selector_loss: a scalar that trains psi only (added to the total as is), or None.
        logs: named detached scalars.
    """

    next_action: torch.Tensor
    choice: torch.Tensor
    selector_loss: torch.Tensor | None = None
    logs: dict[str, torch.Tensor] = field(default_factory=dict)


class ViewObjective(abc.ABC):
    """One way to train the viewpoint selector (see the module docstring)."""

    name: str = ""

    @abc.abstractmethod
    def __call__(
        self,
        selector: ViewSelector,
        decoder: ActionDecoder,
        context: torch.Tensor,
        actions: torch.Tensor,
        nxt: NextChunk,
        explore: Exploration,
        training: bool,
    ) -> Selection:
        """Steps 2-3 of Algorithm 1 in stage two.

        Args:
            selector: pi_psi. decoder: pi_theta.
            context: C_t (B, N, D), with its graph to phi (an objective decides whether psi's
                gradient goes on into phi: detach it if not).
            actions: a_{t:t+T-1} (B, T, A) normalised, the selector's second input.
            nxt: chunk t+T. explore: exploration settings. training: the module's mode.
        """

    @property
    def needs_images(self) -> bool:
        """Whether the objective reads ``nxt.images`` (pixels) rather than contexts only."""
        return False


def anti_collapse(
    selector: ViewSelector,
    explore: Exploration,
    context: torch.Tensor,
    actions: torch.Tensor,
    weights,
    training: bool,
) -> dict[str, torch.Tensor]:
    """The usage-entropy and load-balance terms (``weights.entropy_weight``, ``weights.balance_weight``;
    none when both are 0), from a selector pass on a detached C_t (B, N, D): they train psi only."""
    if not (weights.entropy_weight or weights.balance_weight):
        return {}
    _, probs, choice = explore.choose(selector(context.detach(), actions), training)
    out = {}
    if weights.entropy_weight:
        out["usage_entropy"] = usage_entropy(probs)
    if weights.balance_weight:
        out["load_balance"] = load_balance(probs, choice)
    return out
