"""The paper's selector objective: the straight-through estimator (Sec. 3.3, Algorithm 1 lines 9-16).

``c_hat = softmax(pi_psi(C_t, a_{t:t+T-1}))``, ``y = c_hat + sg(onehot(argmax c_hat) - c_hat)``,
then the next chunk is seen through ``y``:

- ``space: pixels`` (the paper): ``o_{t+T} = y . O_{t+T}``, ``C_{t+T} = g(f(o_{t+T}), s_{t+T})``.
  The selector's gradient for view v is ``dL/dy_v = <dL/do, O^v>``; with the softmax Jacobian it
  moves psi by the first-order estimate ``<dL/do, O^v - O^c>`` of the loss change from the chosen
  camera c to v.
- ``space: context``: ``C_{t+T} = y . [C^v_{t+T}]``, every camera's context computed (or read from
  the cache) first. The forward is identical (``y`` is one-hot in value). The gradient becomes
  ``<dL/dC, C^v - C^c>``: a first-order step between two contexts, both estimates of every view
  by the same MV-MAE, instead of between two unrelated images. It needs no backward through the
  MV-MAE, so it is the path of a frozen (or cached) MV-MAE.

psi learns from lambda1 * L_action(t+T) alone. Through the selector's input C_t that same term also
reaches phi (the chain rule of L_total, as Algorithm 1 line 19 reads); nothing else does.
"""

from __future__ import annotations

from maeselect.models.objectives.base import Exploration, NextChunk, Selection, ViewObjective
from maeselect.models.selector import select_view

SPACES = ("pixels", "context")


class StraightThrough(ViewObjective):
    """The straight-through estimator in pixel space (the paper's) or in context space.

    Args:
        space: ``pixels`` | ``context`` (see the module docstring).
    """

    name = "straight_through"

    def __init__(self, space: str = "pixels"):
        if space not in SPACES:
            raise ValueError(f"straight_through: space must be one of {', '.join(SPACES)}; got {space!r}")
        self.space = space

    @property
    def needs_images(self) -> bool:
        return self.space == "pixels"

    def __call__(self, selector, decoder, context, actions, nxt: NextChunk, explore: Exploration, training):
        logits = selector(context, actions)
        y, probs, choice = explore.choose(logits, training)
        if self.space == "pixels":
            next_context = nxt.encode(select_view(y, nxt.images).unsqueeze(1), choice)
        else:
            candidates = nxt.contexts()  # (B, V, N, D)
            next_context = (y.to(candidates.dtype)[:, :, None, None] * candidates).sum(dim=1)
        loss, _ = decoder.loss(next_context, nxt.qpos, nxt.actions, nxt.is_pad, view=choice)
        p_chosen = probs.gather(1, choice[:, None]).mean().detach()
        return Selection(loss, choice.detach(), logs={"p_chosen": p_chosen})
