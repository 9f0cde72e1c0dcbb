"""A LeRobot v3.0 dataset written by LeRobot itself trains MAE-Select with only the data options changed.

The run is the shipped experiment config (configs/box_in_bin_mae_select.yaml) with the CPU overlay,
through the project's Lightning CLI; the test's own overlay touches only ``data`` (plus trainer limits
that keep it to two steps). Cameras and the model's state / action dimensions come from the data.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import pytest

pytest.importorskip("av")
pytest.importorskip("pyarrow")

from maeselect.train import build_cli  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
FIXTURE = ROOT / "tests" / "data" / "fixtures" / "lerobot_box_in_bin"


@pytest.fixture
def lerobot_data(tmp_path) -> Path:
    return Path(shutil.copytree(FIXTURE, tmp_path / "my_lerobot_dataset"))


DATA_ONLY = """
data:
  init_args: {{data_dir: {data}, task: null, cameras: null, episodes: null, image_size: 32, crop_size: 24}}
"""
SHORT = """
trainer: {{max_epochs: 1, limit_train_batches: 2, limit_val_batches: 1, enable_progress_bar: false,
  default_root_dir: {root}, logger: false}}
"""


def _argv(tmp_path: Path, data: Path, experiment: Path, *extra: str) -> list[str]:
    overlay = tmp_path / "my_data.yaml"
    overlay.write_text(DATA_ONLY.format(data=data))
    short = tmp_path / "short.yaml"
    short.write_text(SHORT.format(root=tmp_path / "run"))
    return ["--config", str(experiment), "--config", str(CONFIGS / "cpu.yaml"),
            "--config", str(overlay), "--config", str(short), *extra]


def test_lerobot_written_dataset_trains_mae_select_with_only_data_options(lerobot_data, tmp_path, caplog):
    with caplog.at_level(logging.INFO, logger="maeselect.train"):
        cli = build_cli(["fit", *_argv(tmp_path, lerobot_data, CONFIGS / "box_in_bin_mae_select.yaml")])
    assert cli.trainer.global_step == 2
    model, dm = cli.model, cli.datamodule
    assert type(model).__name__ == "PolicyModule" and model.selecting
    assert dm.spec["cameras"] == ["left", "top"] == list(model.cameras)
    assert dm.cache_mode == "ram" and len(dm.episode_infos) == 3
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("inferred from")]
    assert lines == [f"inferred from {lerobot_data}: format lerobot, cameras ['left', 'top'], "
                     "state_dim 7, action_dim 7, episodes 3"]
    assert (tmp_path / "run" / "checkpoints").is_dir() or list((tmp_path / "run").rglob("*.ckpt"))


def test_the_config_of_another_robot_fits_the_data_with_only_data_options(lerobot_data, tmp_path, caplog):
    # configs/insertion_* are for the 14-dof bimanual robot; they name no dims, so they fit 7-dof data.
    with caplog.at_level(logging.INFO, logger="maeselect.train"):
        cli = build_cli(_argv(tmp_path, lerobot_data, CONFIGS / "insertion_mae_select.yaml"), run=False)
    assert (cli.model.hparams.state_dim, cli.model.hparams.action_dim) == (7, 7)
    assert list(cli.model.cameras) == ["left", "top"]
    assert any("state_dim 7, action_dim 7" in r.getMessage() for r in caplog.records)


def test_mv_mae_pretraining_reads_its_state_dim_from_the_data(lerobot_data, tmp_path):
    overlay = tmp_path / "my_data.yaml"
    overlay.write_text(f"data:\n  init_args: {{data_dir: {lerobot_data}, task: null, cameras: null, "
                       "episodes: null}\n")
    mae = CONFIGS / "mae"
    argv = ["--config", str(mae / "insertion.yaml"), "--config", str(mae / "cpu.yaml"),
            "--config", str(overlay)]
    cli = build_cli(argv, run=False)
    assert cli.model.mae.state_dim == 7


def test_a_config_that_names_other_dims_is_refused(lerobot_data, tmp_path):
    experiment = CONFIGS / "box_in_bin_mae_select.yaml"
    argv = _argv(tmp_path, lerobot_data, experiment, "--model.init_args.state_dim=14")
    with pytest.raises(ValueError, match=r"state_dim = 14 but the data in .* has state_dim = 7"):
        build_cli(["fit", *argv])
