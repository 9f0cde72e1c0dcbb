"""The viewpoint selector pi_psi and its straight-through estimator (paper Sec. 3.3, Algorithm 1 lines 9-13).

- :class:`ViewSelector`: a transformer encoder over the context C_t and the current chunk's actions
  a_{t:t+T-1}; a learned [SEL] token's output gives logits over the V views for chunk t+T.
- :func:`straight_through`: ``c_hat = softmax(logits)``, ``y_hard = onehot(argmax c_hat)`` and
  ``y = c_hat + sg(y_hard - c_hat)``: one-hot forward, softmax backward.
- :func:`select_view`: ``o_{t+T} = y . O_{t+T}``, the product through which the next chunk's action loss
  reaches psi. There is no view label and no view loss.

Options against collapse onto one view (the known failure of straight-through routers), all off by
default, which is the paper's setting: temperature, Gumbel noise and epsilon-random choices in
:func:`straight_through`; :func:`usage_entropy` and :func:`load_balance` as extra loss terms.

Shapes: ``B`` batch, ``N`` context tokens, ``D`` context width, ``T`` chunk size, ``A`` action dim,
``V`` views.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn


class ViewSelector(nn.Module):
    """pi_psi(v_{t+T} | C_t, a_{t:t+T-1}): logits (B, V) over the views of the next chunk.

    Tokens: ``[SEL] + proj(C_t) + proj(a_1..a_T)``. Every token gets a learned type embedding (SEL,
    context, action) and a learned index embedding (context token i, action step j); the [SEL]
    output, layer-normed, is mapped to V logits. The context index embedding is why the number of
    context tokens is bounded by ``max_context_tokens``.

    Args:
        context_dim: width D of C_t.
        action_dim: A.
        chunk_size: T.
        num_views: V, the number of cameras to choose from.
        hidden: transformer width.
        depth: transformer layers.
        heads: attention heads.
        max_context_tokens: the most context tokens ``forward`` accepts.
        dropout: dropout inside the layers.
    """

    def __init__(
        self,
        context_dim: int,
        action_dim: int,
        chunk_size: int,
        num_views: int,
        hidden: int = 256,
        depth: int = 2,
        heads: int = 4,
        max_context_tokens: int = 1024,
        dropout: float = 0.0,
    ):
        super().__init__()
        if num_views < 2:
            raise ValueError(
                f"a viewpoint selector needs at least 2 views to choose from; got num_views={num_views}"
            )
        if hidden % heads:
            raise ValueError(f"hidden ({hidden}) must be divisible by heads ({heads})")
        self.context_dim = context_dim
        self.action_dim = action_dim
        self.chunk_size = chunk_size
        self.num_views = num_views
        self.max_context_tokens = max_context_tokens
        self.context_in = nn.Linear(context_dim, hidden)
        self.action_in = nn.Linear(action_dim, hidden)
        self.sel = nn.Parameter(torch.randn(1, 1, hidden) * 0.02)
        self.token_type = nn.Parameter(torch.randn(3, hidden) * 0.02)  # 0 = SEL, 1 = context, 2 = action
        self.context_pos = nn.Parameter(torch.randn(1, max_context_tokens, hidden) * 0.02)
        self.action_pos = nn.Parameter(torch.randn(1, chunk_size, hidden) * 0.02)
        layer = nn.TransformerEncoderLayer(
            hidden, heads, 4 * hidden, dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(hidden)
        self.head = nn.Linear(hidden, num_views)

    def forward(
        self, context: torch.Tensor, actions: torch.Tensor, is_pad: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Logits (B, V) from ``context`` (B, N, D) and ``actions`` (B, T, A) (normalised).

        ``is_pad`` (B, T) bool, optional: padded action steps are masked out of attention.
        """
        if context.dim() != 3 or context.shape[-1] != self.context_dim:
            raise ValueError(
                f"ViewSelector: context must be (B, N, {self.context_dim}); got {tuple(context.shape)}"
            )
        b, n = context.shape[:2]
        if not 1 <= n <= self.max_context_tokens:
            raise ValueError(
                f"ViewSelector: {n} context tokens, but max_context_tokens={self.max_context_tokens} "
                "(raise it in the selector's config)"
            )
        if actions.shape != (b, self.chunk_size, self.action_dim):
            raise ValueError(
                f"ViewSelector: actions must be ({b}, {self.chunk_size}, {self.action_dim}); "
                f"got {tuple(actions.shape)}"
            )
        tokens = torch.cat(
            [
                (self.sel + self.token_type[0]).expand(b, -1, -1),
                self.context_in(context) + self.context_pos[:, :n] + self.token_type[1],
                self.action_in(actions) + self.action_pos + self.token_type[2],
            ],
            dim=1,
        )
        mask = None
        if is_pad is not None:
            keep = torch.zeros(b, 1 + n, dtype=torch.bool, device=is_pad.device)
            mask = torch.cat([keep, is_pad.bool()], dim=1)
        out = self.encoder(tokens, src_key_padding_mask=mask)
        return self.head(self.norm(out[:, 0]))


def straight_through(
    logits: torch.Tensor,
    temperature: float = 1.0,
    gumbel: bool = False,
    epsilon: float = 0.0,
    training: bool = True,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Discrete view choice with the straight-through estimator: ``y = p + sg(onehot - p)``.

    Args:
        logits: (B, V) selector logits.
        temperature: divides the logits before the softmax (1 = the paper).
        gumbel: add Gumbel(0, 1) noise to the logits when ``training`` (sampling instead of argmax;
            the probabilities, and so the gradient, are those of the noisy logits, as Gumbel-softmax).
        epsilon: when ``training``, each sample's view is replaced, with this probability, by a view
            drawn uniformly (exploration; the gradient still flows through ``p`` of the chosen view).
        training: Gumbel noise and epsilon choices apply only in training; at evaluation the choice is
            always the argmax.
        generator: source of the Gumbel / epsilon randomness.

    Returns:
        ``(y, probs, index)``: ``y`` (B, V) exactly one-hot in value with the gradient of ``probs``;
        ``probs`` (B, V) the softmax; ``index`` (B,) long, the chosen view.
    """
    if logits.dim() != 2 or logits.shape[1] < 2:
        raise ValueError(f"straight_through: logits must be (B, V>=2); got {tuple(logits.shape)}")
    if temperature <= 0:
        raise ValueError(f"straight_through: temperature must be > 0; got {temperature}")
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"straight_through: epsilon must be in [0, 1]; got {epsilon}")
    b, v = logits.shape
    device = generator.device if generator is not None else logits.device
    if gumbel and training:
        u = torch.rand((b, v), generator=generator, device=device).to(logits.device, logits.dtype)
        tiny = torch.finfo(logits.dtype).tiny
        logits = logits - torch.log((-torch.log(u.clamp(min=tiny))).clamp(min=tiny))
    probs = F.softmax(logits / temperature, dim=-1)
    index = probs.argmax(dim=-1)
    if training and epsilon > 0:
        explore = torch.rand(b, generator=generator, device=device).to(logits.device) < epsilon
        random_view = torch.randint(0, v, (b,), generator=generator, device=device).to(logits.device)
        index = torch.where(explore, random_view, index)
    hard = F.one_hot(index, v).to(probs.dtype)
    # Written as hard + (p - sg(p)) rather than p + sg(hard - p): the same value and gradient, but
    # p - p is exactly 0 in floating point while p + (1 - p) can round to 1 - 2^-24.
    y = hard + (probs - probs.detach())
    return y, probs, index


def select_view(y: torch.Tensor, images: torch.Tensor) -> torch.Tensor:
    """``y . O``: the view chosen by ``y`` (B, V) from ``images`` (B, V, 3, H, W) float -> (B, 3, H, W).

    Equal to ``einsum('bv,bvchw->bchw', y, images)``. Written as a broadcast product and sum so that
    no matmul runs: with TF32 matmuls enabled on a GPU, an einsum would round the selected pixels.
    """
    if y.dim() != 2 or images.dim() != 5 or images.shape[:2] != y.shape:
        raise ValueError(f"select_view: y (B, V) and images (B, V, C, H, W) must agree; got "
                         f"{tuple(y.shape)} and {tuple(images.shape)}")
    if not images.is_floating_point():
        raise TypeError(f"select_view needs float images (uint8 -> .float() / 255); got {images.dtype}")
    return (y.to(images.dtype)[:, :, None, None, None] * images).sum(dim=1)


def usage_entropy(probs: torch.Tensor, normalize: bool = False) -> torch.Tensor:
    """Batch-level view-usage entropy ``H(mean_b p_b) = -sum_v P_v log P_v`` (nats).

    ``P_v`` is the mean probability of view v over the batch: log V when the batch uses all views
    evenly (even if each sample is confident), 0 when every sample puts all mass on one view. Add
    ``-weight * usage_entropy(probs)`` to the loss to push against collapse; ``normalize`` divides by
    log V (range [0, 1]).
    """
    mean = probs.mean(dim=0)
    entropy = -(mean * torch.log(mean.clamp(min=1e-12))).sum()
    return entropy / math.log(probs.shape[-1]) if normalize else entropy


def load_balance(probs: torch.Tensor, hard: torch.Tensor) -> torch.Tensor:
    """Switch-Transformer load-balancing term ``V * sum_v f_v P_v``.

    ``f_v`` is the fraction of the batch whose chosen view is v (from ``hard``: (B, V) one-hot or (B,)
    indices; no gradient), ``P_v`` the mean probability of view v (with gradient). It equals 1 when
    choices and probabilities are uniform over the views and V when all collapse onto one view; its
    gradient lowers the probability of over-used views. Add ``weight * load_balance(probs, index)``.
    """
    v = probs.shape[-1]
    if hard.dim() == 1:
        hard = F.one_hot(hard.long(), v)
    f = hard.detach().to(probs.dtype).mean(dim=0)
    return v * (f * probs.mean(dim=0)).sum()


def average_gradients(selector: nn.Module, reduce: Callable[[torch.Tensor], torch.Tensor]) -> None:
    """Replace the gradients of ``selector``'s parameters by ``reduce`` of them (the mean over DDP ranks).

    DDP synchronises only the parameters that require grad when it wraps the model, and the selector
    is frozen then (stage one); in stage two its gradients would stay per-rank. One flat ``reduce``
    call for all of them; idempotent, so harmless where DDP did track them.
    """
    grads = [p.grad for p in selector.parameters() if p.grad is not None]
    if grads:
        flat = reduce(torch.cat([g.reshape(-1) for g in grads]))
        for g, avg in zip(grads, torch.split(flat, [g.numel() for g in grads]), strict=True):
            g.copy_(avg.view_as(g))
