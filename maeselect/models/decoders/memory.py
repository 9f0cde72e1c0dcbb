"""The memory an action decoder cross-attends to, built in one place for both transformer decoders.

The memory is ``[other tokens (diffusion step, qpos, or ACT's style latent, qpos), context tokens]``:
each context token is ``context_in(C) + type(context)``, as before. Cross-attention reads it as an
unordered set: with no more than that, a decoder serving several cameras cannot tell which camera's
block of C_t (observed or estimated by the MV-MAE) a token belongs to, nor where in its view's patch
grid it sits. Diffusion Policy adds a learned position embedding to every condition token; ACT adds
2D sine positions; ``ResNetEncoder`` here adds sin-cos positions and a view embedding.

``memory_embedding: true`` (an option of both decoders; off by default, so committed results
reproduce and old checkpoints load unchanged) adds to every context token

- a learned embedding of its view (which camera's block it is in; :class:`TokenLayout`),
- the fixed sin-cos embedding of its position within that view's block (2D over the patch grid
  when the block is a square grid, else 1D),
- a learned embedding of whether that view was observed or estimated for this sample.

The layout of C_t is the observation encoder's to say
(:class:`~maeselect.models.observation_encoder.TokenLayout`, ``ObservationEncoder.token_layout``);
the policy module hands it to the decoder (``ActionDecoder.set_token_layout``) before training.

Shapes: ``B`` batch, ``N`` context tokens, ``D`` context width, ``d`` decoder width.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from maeselect.models.observation_encoder import TokenLayout
from maeselect.models.pos_embed import sincos_1d, sincos_2d

__all__ = ["MemoryEmbedding", "TokenLayout", "block_positions", "context_memory"]


def block_positions(tokens: int, dim: int) -> torch.Tensor:
    """(tokens, dim) fixed sin-cos positions within one view's block: 2D over a square patch grid
    (``dim`` divisible by 4), else 1D over the token index."""
    side = math.isqrt(tokens)
    if side * side == tokens and dim % 4 == 0:
        return sincos_2d(dim, side)
    return sincos_1d(torch.arange(tokens), dim).float()


class MemoryEmbedding(nn.Module):
    """Per-token view, position and observed/estimated embedding of C_t (see the module docstring).

    The view and observed embeddings are learned (initialised as the decoders' type embeddings);
    the position is fixed, as the MV-MAE's and ACT's are. Args: ``dim`` the decoder width d,
    ``layout`` the :class:`TokenLayout` of C_t.
    """

    def __init__(self, dim: int, layout: TokenLayout):
        super().__init__()
        self.layout = layout
        self.dim = dim
        self.view = nn.Embedding(layout.num_views, dim)
        self.observed = nn.Embedding(2, dim)  # 0 = estimated by the MV-MAE, 1 = observed
        nn.init.normal_(self.view.weight, std=0.02)
        nn.init.normal_(self.observed.weight, std=0.02)
        ids = torch.tensor(layout.camera_ids, dtype=torch.long)
        self.register_buffer("camera_ids", ids, persistent=False)

    def token_views(
        self, n: int, view: torch.Tensor | None, b: int, device: torch.device
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(view id (B, N) long, observed (B, N) bool)`` of every context token."""
        layout = self.layout
        if layout.blocks is None or layout.seen is None:
            if view is None:
                raise ValueError(
                    "memory_embedding: this context's layout needs each sample's camera (view=(B,)); "
                    "the decoder was called without it"
                )
        if layout.blocks is None:
            per_sample = self.camera_ids[view]  # (B,): one block, the seen view
            blocks = per_sample[:, None]  # (B, 1)
        else:
            blocks = torch.tensor(layout.blocks, device=device).expand(b, -1)  # (B, n_blocks)
        if n % blocks.shape[1]:
            raise ValueError(
                f"memory_embedding: {n} context tokens do not split into {blocks.shape[1]} equal view "
                "blocks (the TokenLayout does not describe this context)"
            )
        if view is not None:
            seen = blocks == self.camera_ids[view][:, None]
        else:
            seen = torch.isin(blocks, torch.tensor(layout.seen, device=device))
        per_block = n // blocks.shape[1]
        return blocks.repeat_interleave(per_block, 1), seen.repeat_interleave(per_block, 1)

    def forward(self, n: int, view: torch.Tensor | None, b: int, device: torch.device) -> torch.Tensor:
        """(B, N, d): what is added to the N projected context tokens of a batch of B."""
        ids, seen = self.token_views(n, view, b, device)
        n_blocks = 1 if self.layout.blocks is None else len(self.layout.blocks)
        pos = block_positions(n // n_blocks, self.dim).to(device).repeat(n_blocks, 1)  # (N, d)
        return self.view(ids) + self.observed(seen.long()) + pos


def context_memory(
    context_in: nn.Linear,
    context_type: torch.Tensor,
    context: torch.Tensor,
    embedding: MemoryEmbedding | None,
    view: torch.Tensor | None,
) -> torch.Tensor:
    """The context tokens of the memory (B, N, d): ``context_in(C) + context_type`` (d,), plus, with
    ``embedding``, each token's view, position and observed/estimated embedding.

    ``context`` (B, N, D); ``view`` (B,) each sample's camera or None (see :class:`TokenLayout`).
    """
    tokens = context_in(context) + context_type
    if embedding is None:
        return tokens
    b, n = context.shape[:2]
    return tokens + embedding(n, view, b, context.device).to(tokens.dtype)
