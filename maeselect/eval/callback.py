"""Closed-loop evaluation during training: loss does not predict success, the simulator does.

Every ``every_n_epochs`` epochs (at the end of epochs K-1, 2K-1, ..., the epochs the default
``ModelCheckpoint`` saves), the module being trained is wrapped as a policy
(``CheckpointPolicy(pl_module, in_training=True)``: EMA weights for the rollout, the module's
train/eval mode restored afterwards) and evaluated on ``episodes`` fixed seeds. Logged:
``eval/success_rate``, ``eval/ci95_low``, ``eval/ci95_high``, ``eval/mean_max_reward`` and
``eval/view_usage/<camera>`` (the fraction of chunks whose policy was given that camera).
The eval.json and views.png of each evaluation go to ``<default_root_dir>/eval/epoch_<NNNN>/``.

Distributed training: only global rank zero evaluates (the other ranks skip it and wait for rank
zero at their next collective, which must not time out: keep ``episodes`` small); the metrics are
logged with ``rank_zero_only=True`` so they cannot be monitored by other callbacks.
Runs whose task is unknown (``pl_module.hparams.task`` is None, e.g. real-robot data) skip the
evaluation with one warning.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import lightning as L
from lightning.pytorch.utilities import rank_zero_warn

from maeselect.eval.rollout import DEFAULT_SEED, evaluate


def _checkpoint_policy(pl_module: L.LightningModule, seed: int):
    from maeselect.policy import CheckpointPolicy

    return CheckpointPolicy(pl_module, device=pl_module.device, seed=seed, in_training=True)


class EvalCallback(L.Callback):
    """Evaluate the policy in its simulated task every ``every_n_epochs`` epochs.

    Args:
        every_n_epochs: evaluation period K in epochs.
        episodes: episodes per evaluation (a few: it runs inside training).
        seed: first seed (the same seeds every time, disjoint from the demonstrations').
        video: also write mp4s (slow; off by default).
        out_dir: where the reports go; default ``<trainer.default_root_dir>/eval``.
        policy_factory: ``(pl_module, seed) -> Policy``; default wraps the module as a
            :class:`~maeselect.policy.CheckpointPolicy` in training mode.
    """

    def __init__(
        self,
        every_n_epochs: int = 100,
        episodes: int = 5,
        seed: int = DEFAULT_SEED,
        video: bool = False,
        out_dir: str | None = None,
        policy_factory: Callable[[L.LightningModule, int], object] | None = None,
    ):
        if every_n_epochs < 1 or episodes < 1:
            raise ValueError(f"every_n_epochs and episodes must be >= 1; got {every_n_epochs}, {episodes}")
        self.every_n_epochs = every_n_epochs
        self.episodes = episodes
        self.seed = seed
        self.video = video
        self.out_dir = out_dir
        self.policy_factory = policy_factory or _checkpoint_policy
        self._warned = False
        self.last_report: dict | None = None
        """The eval.json content of the latest evaluation (rank zero only)."""

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        if getattr(trainer, "sanity_checking", False) or not trainer.is_global_zero:
            return
        task = pl_module.hparams.get("task") if hasattr(pl_module.hparams, "get") else None
        if task is None:
            if not self._warned:
                rank_zero_warn(
                    "EvalCallback: the module's hparams name no task (real-robot data?); "
                    "skipping closed-loop evaluation"
                )
                self._warned = True
            return
        out = (
            Path(self.out_dir or Path(trainer.default_root_dir) / "eval")
            / f"epoch_{trainer.current_epoch:04d}"
        )
        policy = self.policy_factory(pl_module, self.seed)
        report = evaluate(
            policy,
            task,
            range(self.seed, self.seed + self.episodes),
            out,
            video=self.video,
            progress=False,
            resume=False,
        )
        self.last_report = report
        chunks = sum(len(e["views"]) for e in report["episodes"])
        metrics = {
            "eval/success_rate": report["success_rate"],
            "eval/ci95_low": report["ci95"][0],
            "eval/ci95_high": report["ci95"][1],
            "eval/mean_max_reward": report["mean_max_reward"],
        }
        for cam, n in report["view_counts"]["overall"].items():
            metrics[f"eval/view_usage/{cam}"] = n / chunks if chunks else 0.0
        for name, value in metrics.items():
            pl_module.log(name, float(value), rank_zero_only=True)
