"""The two-stage schedule of MAE-Select as a callback (paper Sec. 4.3).

Stage one (epochs ``[0, switch)``) trains imitation only; stage two (``[switch, max_epochs)``)
also trains the viewpoint selector. ``switch = round(fraction * max_epochs)``. The switch is
logged, and both the module's ``stage`` buffer and this callback's state are saved in checkpoints,
so a run resumed in stage two stays in stage two.
"""

from __future__ import annotations

import lightning as L
from lightning.pytorch.utilities import rank_zero_info


class SelectorStage(L.Callback):
    """Switch a :class:`~maeselect.policy_module.PolicyModule` to stage two at ``fraction`` of max_epochs."""

    def __init__(self, fraction: float = 0.5):
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"stage_two_at must be in [0, 1]; got {fraction}")
        self.fraction = fraction
        self.switched_at: int | None = None

    def switch_epoch(self, trainer: L.Trainer) -> int:
        max_epochs = trainer.max_epochs if trainer.max_epochs and trainer.max_epochs > 0 else 1
        return round(self.fraction * max_epochs)

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module) -> None:
        if int(pl_module.stage) < 2 and trainer.current_epoch >= self.switch_epoch(trainer):
            pl_module.set_stage(2)
            self.switched_at = trainer.current_epoch
            rank_zero_info(
                f"[maeselect] epoch {trainer.current_epoch}: stage two, the viewpoint selector now trains"
            )
        elif int(pl_module.stage) >= 2:
            pl_module.set_stage(2)  # after a resume: re-apply requires_grad of stage two
        # The same on every rank; sync_dist keeps Lightning's epoch-level reduction consistent under DDP.
        pl_module.log("train/stage_switch_epoch", float(self.switch_epoch(trainer)), sync_dist=True)

    @property
    def state_key(self) -> str:
        return "SelectorStage"

    def state_dict(self) -> dict:
        return {"fraction": self.fraction, "switched_at": self.switched_at}

    def load_state_dict(self, state_dict: dict) -> None:
        self.switched_at = state_dict.get("switched_at")
