"""Exponential moving average of a model's parameters, evaluated instead of the raw weights.

Diffusion Policy evaluates an EMA of the weights, with a warm-up so that early, poor weights are
forgotten quickly: at update number ``n`` (0-based, counted from ``update_after_step``),

    step  = n - 1
    decay = 0                                         if step <= 0
    decay = clamp(1 - (1 + step / inv_gamma) ** -power, min_decay, max_decay)   otherwise
    ema   = decay * ema + (1 - decay) * param

with ``power = 0.75``, ``inv_gamma = 1``, ``max_decay = 0.9999``, ``min_decay = 0``: decay reaches
0.999 after about 10k updates. Parameters that do not require grad (frozen parts) are copied, not
averaged. Buffers (normalisation statistics, ...) are not tracked: they are the model's own.

:class:`EMA` is an ``nn.Module`` holding only buffers, so a LightningModule that owns it as an
attribute moves it to the device and saves it in its checkpoint with no extra code; it has no
parameters, so optimisers never see it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import nn


def _key(name: str) -> str:
    # Buffer names cannot contain '.'; '-' cannot occur in a parameter name, so this is reversible.
    return name.replace(".", "-")


class EMA(nn.Module):
    """EMA of ``model``'s parameters with Diffusion Policy's warm-up schedule (see module docstring).

    Args:
        model: the module whose parameters are averaged (not stored: pass it to each call).
        power, inv_gamma, min_decay, max_decay: the warm-up schedule.
        update_after_step: number of :meth:`update` calls that only copy the weights.

    Use: ``ema.update(model)`` after each optimiser step; ``with ema.average_parameters(model): ...``
    to evaluate with the averaged weights (restored on exit); ``ema.copy_to(model)`` to keep them.
    """

    def __init__(
        self,
        model: nn.Module,
        power: float = 0.75,
        inv_gamma: float = 1.0,
        min_decay: float = 0.0,
        max_decay: float = 0.9999,
        update_after_step: int = 0,
    ):
        super().__init__()
        self.power = power
        self.inv_gamma = inv_gamma
        self.min_decay = min_decay
        self.max_decay = max_decay
        self.update_after_step = update_after_step
        self.names = [name for name, _ in model.named_parameters()]
        for name, param in model.named_parameters():
            self.register_buffer(_key(name), param.detach().clone())
        self.register_buffer("num_updates", torch.tensor(0, dtype=torch.long))

    def decay(self, num_updates: int | None = None) -> float:
        """The decay applied at update number ``num_updates`` (default: the next update)."""
        n = int(self.num_updates) if num_updates is None else num_updates
        step = n - self.update_after_step - 1
        if step <= 0:
            return 0.0
        value = 1.0 - (1.0 + step / self.inv_gamma) ** -self.power
        return max(self.min_decay, min(value, self.max_decay))

    def _pairs(self, model: nn.Module) -> Iterator[tuple[torch.Tensor, nn.Parameter]]:
        params = dict(model.named_parameters())
        if list(params) != self.names:
            missing = sorted(set(self.names) - set(params))[:5]
            extra = sorted(set(params) - set(self.names))[:5]
            raise ValueError(
                f"EMA: the model's parameters differ from those tracked (missing {missing}, new {extra})"
            )
        for name in self.names:
            yield self.get_buffer(_key(name)), params[name]

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """Move the average toward ``model``'s current parameters (call after each optimiser step)."""
        decay = self.decay()
        for shadow, param in self._pairs(model):
            value = param.detach().to(shadow.device, shadow.dtype)
            if param.requires_grad:
                shadow.mul_(decay).add_(value, alpha=1.0 - decay)
            else:
                shadow.copy_(value)
        self.num_updates += 1

    @torch.no_grad()
    def copy_to(self, model: nn.Module) -> None:
        """Overwrite ``model``'s parameters with the averaged ones."""
        for shadow, param in self._pairs(model):
            param.copy_(shadow.to(param.device, param.dtype))

    @contextmanager
    def average_parameters(self, model: nn.Module) -> Iterator[nn.Module]:
        """Within the block ``model`` has the averaged parameters; its own are restored on exit."""
        with torch.no_grad():
            backup = [param.detach().clone() for _, param in self._pairs(model)]
        self.copy_to(model)
        try:
            yield model
        finally:
            with torch.no_grad():
                for (_, param), saved in zip(self._pairs(model), backup, strict=True):
                    param.copy_(saved)

    def extra_repr(self) -> str:
        return (f"{len(self.names)} tensors, power={self.power}, max_decay={self.max_decay}, "
                f"updates={int(self.num_updates)}")
