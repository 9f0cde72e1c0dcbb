"""The action decoder interface pi_theta shared by every policy (paper Sec. 3.3).

An action decoder reads the context tokens C_t (any number of them: 2 views x 196 MV-MAE patches,
or one or two ResNet tokens per view) and the normalised joint state s_t, and

- ``loss`` gives the training loss of an action chunk a_{t:t+T-1} with its padding mask
  (L_action of Algorithm 1, lines 7 and 16);
- ``sample`` draws an action chunk at inference.

Shapes: ``B`` batch, ``N`` context tokens, ``D`` context width, ``S`` state dim, ``T`` chunk size,
``A`` action dim. Actions and qpos are normalised (``maeselect.normalize``) on both sides.
"""

from __future__ import annotations

import abc
import math

import torch
from torch import nn

from maeselect.models.decoders.memory import MemoryEmbedding, TokenLayout


class ActionDecoder(nn.Module, abc.ABC):
    """Base class of the action decoders.

    Args:
        context_dim: width ``D`` of the context tokens.
        state_dim: ``S``, the qpos dimension.
        action_dim: ``A``.
        chunk_size: ``T``, the number of actions predicted at once.
        **hparams: the implementation's own sizes (documented by each subclass).
    """

    def __init__(self, context_dim: int, state_dim: int, action_dim: int, chunk_size: int, **hparams):
        super().__init__()
        for name, value in (("context_dim", context_dim), ("state_dim", state_dim),
                            ("action_dim", action_dim), ("chunk_size", chunk_size)):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{type(self).__name__}: {name} must be a positive int; got {value!r}")
        if hparams:
            raise TypeError(f"{type(self).__name__} got unknown option(s) {sorted(hparams)}")
        self.context_dim = context_dim
        self.state_dim = state_dim
        self.action_dim = action_dim
        self.chunk_size = chunk_size
        self.memory_embed: MemoryEmbedding | None = None

    memory_embedding: bool = False
    """Whether the memory's context tokens carry their view, position and observed/estimated
    embedding (:mod:`~maeselect.models.decoders.memory`); set by the subclasses' option."""
    memory_width: int = 0
    """The decoder width d its memory is built at (subclasses with a memory set it)."""

    def set_token_layout(self, layout: TokenLayout) -> None:
        """Where each token of C_t comes from; builds the memory embedding with ``memory_embedding``
        (a no-op without it). Call before training: the embedding's weights are created here."""
        if self.memory_embedding and (self.memory_embed is None or self.memory_embed.layout != layout):
            self.memory_embed = MemoryEmbedding(self.memory_width, layout)

    def check_memory(self) -> None:
        """Raise when ``memory_embedding`` is on but no layout was given."""
        if self.memory_embedding and self.memory_embed is None:
            raise ValueError(
                f"{type(self).__name__}: memory_embedding: true needs the context's token layout "
                "(set_token_layout(observation.token_layout(...)); the policy module sets it)"
            )

    @abc.abstractmethod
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
        """Training loss of one chunk.

        Args:
            context: (B, N, D) context tokens C_t.
            qpos: (B, S) normalised joint state.
            actions: (B, T, A) normalised target chunk.
            is_pad: (B, T) bool, True past the episode's end; those steps are excluded from the loss.
            generator: optional source of the loss's randomness (noise, timesteps, latent samples).
                Two calls with generators in the same state draw the same randomness: that is how
                the cameras of one chunk are compared with common random numbers.
            reduction: ``mean`` (a scalar, the mean over every non-padded step of the batch) or
                ``none`` (B,): each sample's own mean over its non-padded steps.
            view: optional (B,) camera index each sample's context was seen from (one camera a
                sample). A single decoder serves every camera and ignores it;
                :class:`~maeselect.models.decoders.per_view.PerViewDecoder` routes by it.

        Returns:
            ``(loss, logs)``: the loss to minimise and named scalar parts of it (detached) for logging.
        """

    @abc.abstractmethod
    def sample(
        self,
        context: torch.Tensor,
        qpos: torch.Tensor,
        generator: torch.Generator | None = None,
        view: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """An action chunk (B, T, A), normalised, for ``context`` (B, N, D) and ``qpos`` (B, S).

        The same ``generator`` state gives the same chunk. ``view``: as in :meth:`loss`.
        """

    def check_inputs(
        self,
        context: torch.Tensor,
        qpos: torch.Tensor,
        actions: torch.Tensor | None = None,
        is_pad: torch.Tensor | None = None,
    ) -> None:
        """Raise ``ValueError`` naming the argument whose shape does not fit this decoder."""
        name = type(self).__name__
        if context.dim() != 3 or context.shape[-1] != self.context_dim or context.shape[1] < 1:
            raise ValueError(
                f"{name}: context must be (B, N>=1, {self.context_dim}); got {tuple(context.shape)}"
            )
        b = context.shape[0]
        if qpos.shape != (b, self.state_dim):
            raise ValueError(f"{name}: qpos must be ({b}, {self.state_dim}); got {tuple(qpos.shape)}")
        if actions is not None and actions.shape != (b, self.chunk_size, self.action_dim):
            raise ValueError(
                f"{name}: actions must be ({b}, {self.chunk_size}, {self.action_dim}); "
                f"got {tuple(actions.shape)}"
            )
        if is_pad is not None and (is_pad.shape != (b, self.chunk_size) or is_pad.dtype != torch.bool):
            raise ValueError(
                f"{name}: is_pad must be bool ({b}, {self.chunk_size}); "
                f"got {is_pad.dtype} {tuple(is_pad.shape)}"
            )


REDUCTIONS = ("mean", "none")


def masked_mean(per_step: torch.Tensor, is_pad: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
    """Mean of ``per_step`` (B, T) over the steps where ``is_pad`` (B, T) is False.

    ``reduction="mean"``: one scalar over the whole batch; ``"none"``: (B,), each sample's own mean.
    Steps that are all padding give 0 (with a gradient path), not NaN.
    """
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {', '.join(REDUCTIONS)}; got {reduction!r}")
    valid = (~is_pad).to(per_step.dtype)
    if reduction == "none":
        return (per_step * valid).sum(-1) / valid.sum(-1).clamp(min=1.0)
    return (per_step * valid).sum() / valid.sum().clamp(min=1.0)


def randn(shape: tuple[int, ...], like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """Standard normal noise of ``shape`` on ``like``'s device and dtype.

    Drawn on the generator's own device and then moved, so a CPU generator also seeds GPU runs and
    the same seed gives the same numbers on every device.
    """
    device = generator.device if generator is not None else like.device
    return torch.randn(shape, generator=generator, device=device).to(like.device, like.dtype)


def sinusoidal(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """Sine-cosine embedding (..., dim) of integer or real ``positions`` (...,), ``dim`` even.

    Used for the diffusion step k and for token order inside a chunk.
    """
    if dim % 2:
        raise ValueError(f"a sinusoidal embedding needs an even dimension; got {dim}")
    half = dim // 2
    index = torch.arange(half, device=positions.device, dtype=torch.float32)
    freqs = torch.exp(-math.log(10000.0) * index / max(half - 1, 1))
    angles = positions.float()[..., None] * freqs
    return torch.cat([angles.sin(), angles.cos()], dim=-1)
