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

from maeselect.models.decoders.base import ActionDecoder
from maeselect.models.selector import ViewSelector, straight_through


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
