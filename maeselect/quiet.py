"""The known harmless messages of the libraries maeselect runs on, silenced in one place.

Each entry names the message, where it comes from and why it can go. Everything else still
prints: maeselect's own warnings, every library warning not listed here, and the progress bars.
``cli.py`` calls :func:`install` before any command runs; library users who import maeselect
keep their own warning filters unless they call it too.
"""

from __future__ import annotations

import logging
import re
import warnings

HARMLESS_WARNINGS: tuple[tuple[str, str], ...] = (
    (
        r"`isinstance\(treespec, LeafSpec\)` is deprecated",
        "Lightning's own pytree helper calls an API that torch deprecated; nothing a user can change",
    ),
)
"""(message regex, why): Python warnings dropped."""

HARMLESS_LOG_LINES: tuple[tuple[str, str], ...] = (
    (r"💡 Tip:", "Lightning advertising its cloud logger and model registry"),
    (r"TPU available:", "there is no TPU to use"),
    (r"Loading `train_dataloader` to estimate number of stepping batches", "Lightning's internal step"),
)
"""(message regex, why): Lightning's info lines dropped (its GPU line and everything else stay)."""

LIGHTNING_LOGGERS = ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero")


class _DropHarmless(logging.Filter):
    def __init__(self, patterns: tuple[tuple[str, str], ...]):
        super().__init__()
        self.pattern = re.compile("|".join(f"(?:{p})" for p, _ in patterns))

    def filter(self, record: logging.LogRecord) -> bool:
        return not self.pattern.search(record.getMessage())


def install() -> None:
    """Drop the messages listed above (idempotent)."""
    for message, _ in HARMLESS_WARNINGS:
        warnings.filterwarnings("ignore", message=f".*{message}")
    for name in LIGHTNING_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, _DropHarmless) for f in logger.filters):
            logger.addFilter(_DropHarmless(HARMLESS_LOG_LINES))


def quiet_wandb(trainer) -> None:
    """Stop W&B's "The anonymous setting has no effect" warning: Lightning's WandbLogger always
    passes ``anonymous=None`` to ``wandb.init``, which W&B warns about even when it is unset."""
    for logger in getattr(trainer, "loggers", []):
        init = getattr(logger, "_wandb_init", None)
        if isinstance(init, dict) and init.get("anonymous", False) is None:
            del init["anonymous"]
