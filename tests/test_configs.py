"""Every config in configs/ parses, instantiates and (one per method) trains with the CPU overlay.

Configs are generated (scripts/make_configs.py); the first test fails when they drift from it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
POLICY_CONFIGS = sorted(p for p in CONFIGS.glob("*.yaml") if p.name != "cpu.yaml")
MAE_CONFIGS = sorted(p for p in (CONFIGS / "mae").glob("*.yaml") if p.name != "cpu.yaml")
SIZE = 72


def cli(args: list[str], run: bool = False):
    import lightning as L

    from maeselect.train import MAESelectCLI, trainer_defaults

    return MAESelectCLI(
        L.LightningModule,
        L.LightningDataModule,
        subclass_mode_model=True,
        subclass_mode_data=True,
        trainer_defaults=trainer_defaults(),
        save_config_kwargs={"overwrite": True},
        args=args,
        run=run,
        auto_configure_optimizers=False,
    )


def overlay(path: Path) -> Path:
    return CONFIGS / "mae" / "cpu.yaml" if path.parent.name == "mae" else CONFIGS / "cpu.yaml"


def test_configs_are_generated():
    rc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "make_configs.py"), "--check"], capture_output=True, text=True
    )
    assert rc.returncode == 0, rc.stdout + rc.stderr


@pytest.mark.parametrize("path", POLICY_CONFIGS + MAE_CONFIGS, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_config_parses_and_instantiates(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    c = cli(["--config", str(path), "--config", str(overlay(path)), "--trainer.logger=false"])
    assert c.model is not None and c.datamodule.hparams.cameras


@pytest.fixture(scope="module")
def bin72(tmp_path_factory):
    from maeselect.sim.collect import collect

    out = tmp_path_factory.mktemp("bin72")
    collect("box_in_bin", out, episodes=3, image_size=SIZE, seed=0, workers=1, progress=False)
    return out


FAST = [
    "box_in_bin_dp",
    "box_in_bin_mae_diffusion",
    "box_in_bin_mae_encoder",
    "box_in_bin_act",
    "box_in_bin_mae_act",
    "box_in_bin_mae_select",
]


@pytest.mark.parametrize("name", FAST)
def test_every_method_runs_fast_dev_run(name, bin72, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cli(
        [
            "fit",
            "--config",
            str(CONFIGS / f"{name}.yaml"),
            "--config",
            str(CONFIGS / "cpu.yaml"),
            "--trainer.fast_dev_run=true",
            "--trainer.logger=false",
            f"--data.init_args.data_dir={bin72}",
        ],
        run=True,
    )


def test_decoder_swaps_by_one_config(bin72, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    c = cli(
        [
            "fit",
            "--config",
            str(CONFIGS / "box_in_bin_mae_select.yaml"),
            "--config",
            str(CONFIGS / "decoders" / "act.yaml"),
            "--config",
            str(CONFIGS / "cpu.yaml"),
            "--trainer.fast_dev_run=true",
            "--trainer.logger=false",
            f"--data.init_args.data_dir={bin72}",
        ],
        run=True,
    )
    assert type(c.model.decoder).__name__ == "ACTDecoder" and c.model.selecting
    assert c.model.normalizer.mode == "meanstd"


def test_mae_pretraining_config_trains(bin72, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    c = cli(
        [
            "fit",
            "--config",
            str(CONFIGS / "mae" / "box_in_bin.yaml"),
            "--config",
            str(CONFIGS / "mae" / "cpu.yaml"),
            "--trainer.fast_dev_run=true",
            f"--data.init_args.data_dir={bin72}",
            f"--data.init_args.image_size={SIZE}",
            "--data.init_args.crop_size=64",
            "--model.init_args.mae.init_args.image_size=64",
        ],
        run=True,
    )
    assert c.trainer.state.finished


def test_wandb_offline_run_is_written(bin72, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cli(
        [
            "fit",
            "--config",
            str(CONFIGS / "box_in_bin_dp.yaml"),
            "--config",
            str(CONFIGS / "cpu.yaml"),
            "--trainer.max_epochs=1",
            "--trainer.limit_train_batches=2",
            "--trainer.limit_val_batches=1",
            f"--data.init_args.data_dir={bin72}",
        ],
        run=True,
    )
    runs = list((tmp_path / "runs" / "wandb").glob("offline-run-*"))
    assert runs, f"no offline W&B run under {tmp_path / 'runs'}"
    assert any(f.suffix == ".wandb" for f in runs[0].iterdir())
    # A second run in the same directory does not trip over the saved config.yaml.
    import wandb

    wandb.finish()  # one process runs both here; the CLI gets a new process (and run) each time
    cli(
        [
            "fit",
            "--config",
            str(CONFIGS / "box_in_bin_dp.yaml"),
            "--config",
            str(CONFIGS / "cpu.yaml"),
            "--trainer.max_epochs=1",
            "--trainer.limit_train_batches=1",
            "--trainer.limit_val_batches=0",
            f"--data.init_args.data_dir={bin72}",
        ],
        run=True,
    )
    assert len(list((tmp_path / "runs" / "wandb").glob("offline-run-*"))) == 2


def test_design_card_command_on_a_fresh_directory(tmp_path):
    """The README's example, from a directory with no data: the demonstrations are generated on the fly."""
    env = dict(os.environ, WANDB_MODE="offline")
    rc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "cli.py"),
            "fit",
            "--config",
            str(CONFIGS / "act_insertion.yaml"),
            "--config",
            str(CONFIGS / "cpu.yaml"),
            "--trainer.fast_dev_run",
            "true",
            "--data.init_args.episodes",
            "2",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert rc.returncode == 0, rc.stderr[-3000:]
    assert len(list((tmp_path / "data" / "insertion").glob("episode_*.hdf5"))) == 2


def test_config_typo_names_the_key(tmp_path):
    rc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "cli.py"),
            "fit",
            "--config",
            str(CONFIGS / "box_in_bin_dp.yaml"),
            "--model.init_args.lamda2=0.5",
            "--print_config",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert rc.returncode != 0 and "lamda2" in rc.stderr


TASK_IDS = sorted({p.name.removesuffix("_mae_select.yaml") for p in CONFIGS.glob("*_mae_select.yaml")})


@pytest.mark.parametrize("task", TASK_IDS)
def test_every_task_runs_mae_select_fast_dev_run(task, tmp_path, monkeypatch):
    """Each task's configs (cameras, dims, chunk) agree with the data its task collects."""
    monkeypatch.chdir(tmp_path)
    c = cli(
        [
            "fit",
            "--config",
            str(CONFIGS / f"{task}_mae_select.yaml"),
            "--config",
            str(CONFIGS / "cpu.yaml"),
            "--trainer.fast_dev_run=true",
            "--trainer.logger=false",
            "--data.init_args.episodes=2",
            "--data.init_args.collect_workers=1",
        ],
        run=True,
    )
    assert c.trainer.state.finished and c.datamodule.spec["task"] == task
