"""The ACT action decoder: a CVAE transformer (Zhao et al., 2023), the decoder of Table 2.

Training: a style encoder over ``[CLS, qpos, a_1..a_T]`` gives the posterior ``N(mu, sigma^2)`` of a
style latent z; ``z = mu + sigma * eps``. The decoder reads the memory ``[z token, qpos token, context
tokens]`` through a transformer encoder and answers the chunk from T learned queries.
``L = L1(a_hat, a) over non-padded steps + kl_weight * KL(N(mu, sigma^2) || N(0, I))``.
Inference: z = 0 (the prior's mean), as ACT.
"""

from __future__ import annotations

import torch
from torch import nn

from maeselect.models.decoders.base import ActionDecoder, masked_mean, randn, sinusoidal
from maeselect.models.decoders.memory import context_memory


class ACTDecoder(ActionDecoder):
    """ACT's CVAE transformer over the context tokens C_t.

    Positions: the style encoder adds fixed sin-cos positions to ``[CLS, qpos, actions]``; the memory
    gets learned embeddings marking the latent, the qpos and the context tokens; the context tokens
    are built by :func:`~maeselect.models.decoders.memory.context_memory`, with ``memory_embedding``
    also each token's view, position and observed/estimated embedding (without it they carry only
    what the encoder gave them, so any number N of them works). Unlike DETR/ACT the memory
    positions are added once at the input rather than to the keys of every layer.

    Args:
        context_dim, state_dim, action_dim, chunk_size: see :class:`ActionDecoder`.
        hidden_dim: transformer width (512).
        heads: attention heads (8).
        encoder_layers: layers of the CVAE style encoder (4).
        memory_layers: layers of the transformer encoder over the memory (4; ACT's ``enc_layers``).
        layers: layers of the query decoder (7), all of them used.
        ffn_dim: feed-forward width (3200).
        dropout: dropout (0.1).
        latent_dim: size of the style latent z (32).
        kl_weight: weight of the KL term (10).
        norm_first: pre-norm layers; ACT (DETR) uses post-norm, the default here.
        memory_embedding: add to every context token of the memory its view, its position within
            that view's patch grid and whether the view was observed or estimated
            (:mod:`~maeselect.models.decoders.memory`; off by default).
    """

    def __init__(
        self,
        context_dim: int,
        state_dim: int,
        action_dim: int,
        chunk_size: int,
        hidden_dim: int = 512,
        heads: int = 8,
        encoder_layers: int = 4,
        memory_layers: int = 4,
        layers: int = 7,
        ffn_dim: int = 3200,
        dropout: float = 0.1,
        latent_dim: int = 32,
        kl_weight: float = 10.0,
        norm_first: bool = False,
        memory_embedding: bool = False,
    ):
        super().__init__(context_dim, state_dim, action_dim, chunk_size)
        self.memory_embedding = bool(memory_embedding)
        self.memory_width = hidden_dim
        if hidden_dim % heads or hidden_dim % 2:
            raise ValueError(f"hidden_dim ({hidden_dim}) must be even and divisible by heads ({heads})")
        if layers < 1:
            raise ValueError(f"layers (of the query decoder) must be >= 1; got {layers}")
        self.latent_dim = latent_dim
        self.kl_weight = kl_weight

        def encoder(depth: int) -> nn.TransformerEncoder:
            layer = nn.TransformerEncoderLayer(
                hidden_dim, heads, ffn_dim, dropout, activation="relu", batch_first=True,
                norm_first=norm_first,
            )
            # No nested-tensor fast path: it would make padded and unpadded runs take different kernels.
            return nn.TransformerEncoder(layer, depth, enable_nested_tensor=False)

        # CVAE style encoder q(z | qpos, a_{t:t+T-1}).
        self.cls = nn.Parameter(torch.randn(1, 1, hidden_dim) * 0.02)
        self.style_qpos = nn.Linear(state_dim, hidden_dim)
        self.style_action = nn.Linear(action_dim, hidden_dim)
        positions = sinusoidal(torch.arange(chunk_size + 2), hidden_dim)
        self.register_buffer("style_pos", positions[None], persistent=False)
        self.style_encoder = encoder(encoder_layers)
        self.latent_head = nn.Linear(hidden_dim, 2 * latent_dim)

        # Memory [z, qpos, context] and its encoder.
        self.latent_in = nn.Linear(latent_dim, hidden_dim)
        self.qpos_in = nn.Linear(state_dim, hidden_dim)
        self.context_in = nn.Linear(context_dim, hidden_dim)
        self.memory_pos = nn.Embedding(3, hidden_dim)  # 0 = latent, 1 = qpos, 2 = context
        self.memory_encoder = encoder(memory_layers)

        # Query decoder.
        self.queries = nn.Embedding(chunk_size, hidden_dim)
        layer = nn.TransformerDecoderLayer(
            hidden_dim, heads, ffn_dim, dropout, activation="relu", batch_first=True, norm_first=norm_first
        )
        self.decoder = nn.TransformerDecoder(layer, layers, norm=nn.LayerNorm(hidden_dim))
        self.head = nn.Linear(hidden_dim, action_dim)

    def posterior(
        self, qpos: torch.Tensor, actions: torch.Tensor, is_pad: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mu, logvar)``, each (B, latent_dim), of q(z | qpos, actions); padded actions are masked out."""
        b = actions.shape[0]
        tokens = torch.cat(
            [self.cls.expand(b, -1, -1), self.style_qpos(qpos)[:, None], self.style_action(actions)], dim=1
        )
        tokens = tokens + self.style_pos.to(tokens.dtype)
        keep = torch.zeros(b, 2, dtype=torch.bool, device=is_pad.device)
        out = self.style_encoder(tokens, src_key_padding_mask=torch.cat([keep, is_pad], dim=1))
        mu, logvar = self.latent_head(out[:, 0]).chunk(2, dim=-1)
        return mu, logvar

    def decode(
        self, z: torch.Tensor, context: torch.Tensor, qpos: torch.Tensor, view: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The chunk (B, T, A) for a latent ``z`` (B, latent_dim), ``context`` (B, N, D), ``qpos`` (B, S);
        ``view`` (B,) each sample's camera or None (read by the memory embedding only)."""
        self.check_memory()
        b = context.shape[0]
        memory = torch.cat(
            [
                self.latent_in(z)[:, None] + self.memory_pos.weight[0],
                self.qpos_in(qpos)[:, None] + self.memory_pos.weight[1],
                context_memory(self.context_in, self.memory_pos.weight[2], context, self.memory_embed, view),
            ],
            dim=1,
        )
        memory = self.memory_encoder(memory)
        # Every decoder layer feeds the next and the LAST layer's output is read. The original ACT code
        # took hs[0], the first layer's intermediate output, so layers 2..7 got no gradient and did
        # nothing (a known bug); nn.TransformerDecoder chains all of them.
        out = self.decoder(self.queries.weight[None].expand(b, -1, -1), memory)
        return self.head(out)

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
        """L1 on the non-padded steps + ``kl_weight`` * KL; logs ``l1`` and ``kl``."""
        self.check_inputs(context, qpos, actions, is_pad)
        mu, logvar = self.posterior(qpos, actions, is_pad)
        z = mu + (0.5 * logvar).exp() * randn(tuple(mu.shape), like=mu, generator=generator)
        pred = self.decode(z, context, qpos, view)
        l1 = masked_mean((pred - actions).abs().mean(-1), is_pad, reduction)
        # KL(N(mu, sigma^2) || N(0, 1)) summed over latent dims, averaged over the batch (as ACT).
        kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(-1)
        kl = kl.mean() if reduction == "mean" else kl
        loss = l1 + self.kl_weight * kl
        return loss, {"l1": l1.detach().mean(), "kl": kl.detach().mean()}

    @torch.no_grad()
    def sample(
        self,
        context: torch.Tensor,
        qpos: torch.Tensor,
        generator: torch.Generator | None = None,
        view: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The chunk (B, T, A) at z = 0; deterministic, so ``generator`` is accepted and unused."""
        self.check_inputs(context, qpos)
        z = context.new_zeros(context.shape[0], self.latent_dim)
        return self.decode(z, context, qpos, view)
