"""What a policy run logs, as a callback: the loss terms, the sampled chunk's error and view usage.

:class:`~maeselect.policy_module.PolicyModule` computes the loss terms (``losses``) and returns
them from its steps; this callback logs them, so the module holds Algorithm 1 and not its
bookkeeping. The module attaches it itself (``configure_callbacks``): every trainer that fits a
policy logs the same metrics without a line in the configs.

Logged:

- ``train/<term>`` and ``val/<term>`` for every loss term (``train/loss`` / ``val/loss``: L_total
  and any selector-only terms), and ``train/stage``;
- ``val/action_l1`` (and ``val/action_l1/<camera>`` for a policy that chooses its camera): the mean
  absolute error of a sampled chunk, in physical units, over the first ``val_sample_batches``
  validation batches, with the EMA weights. Loss does not predict success; this is a closer proxy;
- ``train/view_usage/<camera>``: in stage two, the fraction of training samples whose chunk t+T
  the selector gave that camera, per epoch.
"""

from __future__ import annotations

import lightning as L
import torch

from maeselect.contract import ChunkBatch
from maeselect.models.routing import to_float


class PolicyMetrics(L.Callback):
    """Logs a :class:`~maeselect.policy_module.PolicyModule`'s terms; see the module docstring."""

    def __init__(self) -> None:
        self._view_counts: torch.Tensor | None = None

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module) -> None:
        self._view_counts = torch.zeros(len(pl_module.cameras), dtype=torch.long)

    def on_train_batch_end(self, trainer: L.Trainer, pl_module, outputs, batch: ChunkBatch, batch_idx: int):
        terms = outputs["terms"]
        if "choice" in terms and int(pl_module.stage) >= 2 and self._view_counts is not None:
            self._view_counts += torch.bincount(terms["choice"].cpu(), minlength=len(pl_module.cameras))
        bs = batch["images"].shape[0]
        for k, v in terms.items():
            if k != "choice":
                name = f"train/{k}" if k != "total" else "train/loss"
                pl_module.log(name, v, batch_size=bs, prog_bar=k == "total")
        pl_module.log("train/stage", pl_module.stage.float(), batch_size=bs)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module) -> None:
        counts = self._view_counts
        total = int(counts.sum()) if counts is not None else 0
        if pl_module.selecting and total:
            for cam, n in zip(pl_module.cameras, counts.tolist(), strict=True):
                pl_module.log(f"train/view_usage/{cam}", n / total, sync_dist=True)

    def on_validation_batch_end(
        self,
        trainer: L.Trainer,
        pl_module,
        outputs,
        batch: ChunkBatch,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        bs = batch["images"].shape[0]
        for k, v in outputs.items():
            if k != "choice":
                pl_module.log(f"val/{k}" if k != "total" else "val/loss", v, batch_size=bs, sync_dist=True)
        if batch_idx >= pl_module.hparams.val_sample_batches:
            return
        # A policy that chooses its camera is measured on each camera it can be given. The means are
        # the module's torchmetrics (they move with it and aggregate over batches and DDP ranks).
        keep = ~batch["is_pad"].bool()
        with pl_module.ema_weights():
            for cam in pl_module.cameras if pl_module.selecting else [None]:
                view = None if cam is None else pl_module.cameras.index(cam)
                err = (sample_chunk(pl_module, batch, view) - batch["actions"].float()).abs()[keep]
                pl_module.val_l1["all"].update(err)
                if cam is not None:
                    pl_module.val_l1[cam].update(err)
                    pl_module.log(f"val/action_l1/{cam}", pl_module.val_l1[cam], batch_size=bs)
        pl_module.log("val/action_l1", pl_module.val_l1["all"], batch_size=bs)


@torch.no_grad()
def sample_chunk(
    module, batch: ChunkBatch, view: int | None = None, generator: torch.Generator | None = None
) -> torch.Tensor:
    """An action chunk (B, T, A) in physical units sampled by ``module`` for chunk t of ``batch``.

    Fixed-view methods see their views; MAE-Select sees camera ``view`` (index; default 0).
    """
    images = to_float(batch["images"])
    b = images.shape[0]
    ids = (
        module.view_ids.expand(b, -1)
        if not module.selecting
        else torch.full((b, 1), view or 0, dtype=torch.long, device=images.device)
    )
    views = images[torch.arange(b, device=images.device)[:, None], ids]
    qpos = module.normalizer.normalize("qpos", batch["qpos"].float())
    actions, _ = module.act(views, ids, qpos, generator)
    return actions
