"""One action decoder per camera: pi_theta^v, chosen by the camera each context was seen from.

MAE-Select needs one policy that acts from whichever camera the selector picked. With one shared
decoder that policy was far weaker than a one-camera policy given the same camera (BENCHMARKS.md,
issue 18: on box_in_bin_disturbance it reached the box in 4-6% of episodes given ``left``, where
MAE-Diffusion on ``left`` alone reached it in 96-100%). ``PerViewDecoder`` keeps the MV-MAE (phi)
and the selector (psi) shared and gives every camera its own decoder: sample i's loss and chunk
come from ``heads[view[i]]``. The selector still chooses among cameras; what it chooses is now
also which decoder acts.

It is an option of the policy module (``decoder_per_view: true``), built from the configured
decoder once per camera; with it the decoder parameters grow V-fold and the compute per sample
stays that of one decoder. Off by default: the paper shares one decoder.

Randomness: samples are routed in camera order, each head drawing from ``generator`` for its own
samples. When the whole batch has one camera (the counterfactual objective's passes, evaluation
with a fixed camera) this is exactly the head's own draw, so common random numbers still hold.
"""

from __future__ import annotations

import torch
from torch import nn

from maeselect.models.decoders.base import ActionDecoder
from maeselect.models.decoders.memory import TokenLayout
from maeselect.models.routing import camera_groups, in_batch_order


class PerViewDecoder(ActionDecoder):
    """``heads[v]`` decodes the samples seen from camera v.

    Args:
        heads: one decoder per camera, in the policy's camera order (V >= 1), all of one width.
    """

    def __init__(self, heads: list[ActionDecoder]):
        if not heads:
            raise ValueError("PerViewDecoder needs at least one head")
        def sizes(d: ActionDecoder) -> tuple[int, int, int, int]:
            return d.context_dim, d.state_dim, d.action_dim, d.chunk_size

        super().__init__(*sizes(heads[0]))
        for i, h in enumerate(heads):
            if sizes(h) != sizes(heads[0]):
                raise ValueError(
                    f"PerViewDecoder: head {i} has sizes {sizes(h)}, head 0 has {sizes(heads[0])} "
                    "(context, state, action, chunk)"
                )
        self.heads = nn.ModuleList(heads)

    def set_token_layout(self, layout: TokenLayout) -> None:
        """Every head reads the same context layout."""
        for head in self.heads:
            head.set_token_layout(layout)

    def _groups(self, view: torch.Tensor | None, b: int) -> list[tuple[int, torch.Tensor | None]]:
        return camera_groups(view, b, len(self.heads), "PerViewDecoder")

    def loss(
        self,
        context: torch.Tensor,
        qpos: torch.Tensor,
        actions: torch.Tensor,
        is_pad: torch.Tensor,
        generator: torch.Generator | None = None,
        reduction: str = "mean",
        view: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Each head's loss on its samples. ``mean``: the heads' means weighted by their non-padded
        steps, which is the one-decoder mean over the batch's steps; ``none``: (B,) in batch order."""
        b = context.shape[0]
        groups = self._groups(view, b)
        if len(groups) == 1:
            return self.heads[groups[0][0]].loss(context, qpos, actions, is_pad, generator, reduction, view)
        parts, logs, weights = [], {}, []
        for v, rows in groups:
            loss, part_logs = self.heads[v].loss(
                context[rows], qpos[rows], actions[rows], is_pad[rows], generator, reduction, view[rows]
            )
            parts.append((rows, loss))
            weights.append((~is_pad[rows]).sum().to(context.dtype))
            for k, val in part_logs.items():
                logs.setdefault(k, []).append(val)
        if reduction == "none":
            return in_batch_order(parts, b), {}
        # A head whose samples are all padding weighs nothing, as its steps would in one decoder's mean.
        steps = torch.stack(weights)
        w = steps / steps.sum().clamp(min=1.0)
        total = sum(wi * loss for wi, (_, loss) in zip(w, parts, strict=True))
        return total, {k: sum(wi * x for wi, x in zip(w, vals, strict=True)) for k, vals in logs.items()}

    def sample(
        self,
        context: torch.Tensor,
        qpos: torch.Tensor,
        generator: torch.Generator | None = None,
        view: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(B, T, A): each sample's chunk from its camera's head."""
        b = context.shape[0]
        groups = self._groups(view, b)
        if len(groups) == 1:
            return self.heads[groups[0][0]].sample(context, qpos, generator=generator, view=view)
        parts = [
            (rows, self.heads[v].sample(context[rows], qpos[rows], generator=generator, view=view[rows]))
            for v, rows in groups
        ]
        return in_batch_order(parts, b)
