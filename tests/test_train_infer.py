"""Before any data exists, a config without state / action dims gets the task's (what will be collected)."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from maeselect.sim.registry import task_class
from maeselect.train import build_cli

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.parametrize("task", ["insertion", "phone_on_base"])
def test_dims_come_from_the_task_when_no_data_is_collected_yet(task, tmp_path, caplog):
    data = tmp_path / "not_collected"
    with caplog.at_level(logging.INFO, logger="maeselect.train"):
        cli = build_cli(["--config", str(CONFIGS / f"{task}_dp.yaml"), "--config", str(CONFIGS / "cpu.yaml"),
                         f"--data.init_args.data_dir={data}", f"--trainer.default_root_dir={tmp_path}",
                         "--trainer.logger=false"], run=False)
    cls = task_class(task)
    assert (cli.model.hparams.state_dim, cli.model.hparams.action_dim) == (cls.state_dim, cls.action_dim)
    assert not data.exists()  # inferring collects nothing: prepare_data does, when fit runs
    assert any(r.getMessage().startswith(f"inferred from task {task} (no data yet") for r in caplog.records)


def test_a_dim_named_on_the_command_line_is_kept(tmp_path):
    cli = build_cli(["--config", str(CONFIGS / "insertion_dp.yaml"), "--config", str(CONFIGS / "cpu.yaml"),
                     f"--data.init_args.data_dir={tmp_path / 'none'}", "--model.init_args.state_dim=3",
                     f"--trainer.default_root_dir={tmp_path}", "--trainer.logger=false"], run=False)
    assert cli.model.hparams.state_dim == 3 and cli.model.hparams.action_dim == 14
