"""``cli.py fit`` writes its training seed into every checkpoint and ``cli.py eval`` records it in
eval.json (``train_seed``); older checkpoints fall back to the run's saved config.yaml.

A real fit through the project's Lightning CLI (Diffusion Policy at the CPU overlay, two collected
box_in_bin episodes, one training step) and a real one-episode evaluation."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import torch

import cli
from maeselect.eval.cli import training_seed
from maeselect.train import TRAIN_SEED_KEY, build_cli

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_eval_records_the_checkpoints_training_seed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    build_cli(
        [
            "fit",
            "--config", str(CONFIGS / "box_in_bin_dp.yaml"),
            "--config", str(CONFIGS / "cpu.yaml"),
            "--seed_everything=7",
            f"--data.init_args.data_dir={tmp_path / 'data'}",
            "--data.init_args.episodes=2",
            "--data.init_args.collect_workers=1",
            "--data.init_args.chunk_size=20",
            "--trainer.max_epochs=1",
            "--trainer.limit_train_batches=1",
            "--trainer.limit_val_batches=0",
            "--trainer.enable_progress_bar=false",
            "--trainer.logger=lightning.pytorch.loggers.CSVLogger",
            f"--trainer.logger.save_dir={tmp_path / 'logs'}",
        ]
    )  # fmt: skip
    (ckpt,) = tmp_path.glob("logs/**/checkpoints/last.ckpt")
    assert torch.load(ckpt, map_location="cpu", weights_only=False)[TRAIN_SEED_KEY] == 7
    assert training_seed(ckpt) == 7

    out = tmp_path / "ev"
    argv = ["eval", "--ckpt_path", str(ckpt), "--episodes", "1", "--out", str(out), "--no-progress"]
    assert cli.main(argv) == 0
    assert json.loads((out / "eval.json").read_text())["train_seed"] == 7

    # A checkpoint from before the seed was written: the run's config.yaml (one folder up) says it.
    old = ckpt.parent / "old.ckpt"
    state = torch.load(ckpt, map_location="cpu", weights_only=False)
    del state[TRAIN_SEED_KEY]
    torch.save(state, old)
    assert (ckpt.parent.parent / "config.yaml").is_file()
    assert training_seed(old) == 7
    # Moved away from its run, nothing says it: unknown.
    alone = tmp_path / "alone" / "old.ckpt"
    alone.parent.mkdir()
    shutil.copy(old, alone)
    assert training_seed(alone) is None


def test_the_expert_has_no_training_seed(tiny, tmp_path):
    out = tmp_path / "ev"
    argv = [
        "eval",
        "--expert",
        tiny,
        "--episodes",
        "1",
        "--out",
        str(out),
        "--no-progress",
        "--chunk-size",
        "20",
    ]
    assert cli.main(argv) == 0
    assert json.loads((out / "eval.json").read_text())["train_seed"] is None
