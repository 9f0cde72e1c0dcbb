"""The evaluation callback inside a real Lightning training loop."""

from __future__ import annotations

import json

import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader, TensorDataset

from maeselect.eval import ExpertPolicy
from maeselect.eval.callback import EvalCallback


class TinyRegression(L.LightningModule):
    """A real (tiny) module that trains; it names its task in hparams as PolicyModule does."""

    def __init__(self, task: str | None):
        super().__init__()
        self.save_hyperparameters()
        self.net = torch.nn.Linear(2, 1)

    def training_step(self, batch, batch_idx):
        x, y = batch
        return torch.nn.functional.mse_loss(self.net(x), y)

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def fit(module, callback, tmp_path, epochs=4):
    data = DataLoader(TensorDataset(torch.randn(8, 2), torch.randn(8, 1)), batch_size=4)
    trainer = L.Trainer(
        max_epochs=epochs,
        accelerator="cpu",
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
        callbacks=[callback],
    )
    trainer.fit(module, data)
    return trainer


def test_callback_evaluates_every_k_epochs_and_logs(tiny, tmp_path):
    calls = []

    def expert(module, seed):
        calls.append(module.current_epoch)
        return ExpertPolicy(module.hparams.task, chunk_size=20)

    cb = EvalCallback(every_n_epochs=2, episodes=4, seed=100000, policy_factory=expert)
    trainer = fit(TinyRegression(tiny), cb, tmp_path)
    assert calls == [1, 3]  # the ends of epochs 2 and 4, as ModelCheckpoint(every_n_epochs=2)
    metrics = trainer.callback_metrics
    assert metrics["eval/success_rate"].item() == pytest.approx(0.75)  # 100003 fails by design
    assert metrics["eval/view_usage/top"].item() == 1.0 and metrics["eval/view_usage/side"].item() == 0.0
    report = json.loads((tmp_path / "eval" / "epoch_0003" / "eval.json").read_text())
    assert report["n_episodes"] == 4 and report["seeds"][0] == 100000
    assert (tmp_path / "eval" / "epoch_0001" / "eval.json").is_file()


def test_callback_skips_runs_without_a_task(tmp_path):
    cb = EvalCallback(
        every_n_epochs=1, episodes=1, policy_factory=lambda m, s: pytest.fail("must not evaluate")
    )
    with pytest.warns(UserWarning, match="name no task"):
        fit(TinyRegression(None), cb, tmp_path, epochs=2)
    assert cb.last_report is None
