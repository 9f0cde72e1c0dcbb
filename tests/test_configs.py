"""Every config in configs/ parses, instantiates and trains one step with the CPU overlay (in `make test`,
one per task and per method; in `make test-all`, every one).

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
    from maeselect.train import build_cli

    return build_cli(args, run=run)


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


@pytest.fixture(scope="module")
def task_data(tmp_path_factory):
    """A tiny collection per task (2 episodes at 72 px), made once and shared by the configs."""
    from maeselect.sim.collect import collect

    made: dict[str, Path] = {}

    def get(task: str) -> Path:
        if task not in made:
            out = tmp_path_factory.mktemp(task)
            collect(task, out, episodes=2, image_size=SIZE, seed=0, workers=1, progress=False)
            made[task] = out
        return made[task]

    return get


def _task_of(path: Path) -> str:
    import yaml

    return yaml.safe_load(path.read_text())["data"]["init_args"]["task"]


# `make test` trains one config per task and per method (each task's data and cameras, each method's
# modules); `make test-all` trains every one. The configs are generated from one table
# (scripts/make_configs.py), so a task's other methods differ from these only in their rows there.
FAST_CONFIGS = {
    "act_insertion",  # the design card's command
    "box_in_bin_mae_select",
    "box_in_bin_disturbance_dp",
    "box_in_bin_screen_dp_select",
    "box_in_cabinet_mae_act",
    "insertion_mae_diffusion",
    "peek_pick_mae_diffusion",
    "peek_bin_dp",
    "peek_two_bins_mae_select",  # 8 cameras: the MV-MAE and the selector at the suite's widest
    "phone_on_base_mae_encoder",
    "pick_up_cup_act",
    "take_umbrella_dp_select",
    "unplug_charger_mae_diffusion",
}


def _method_of(path: Path) -> str:
    task = _task_of(path)
    return path.stem.removeprefix(task + "_") if path.stem.startswith(task + "_") else path.stem.split("_")[0]


def test_the_fast_configs_cover_every_task_and_method():
    fast = [p for p in POLICY_CONFIGS if p.stem in FAST_CONFIGS]
    assert len(fast) == len(FAST_CONFIGS), sorted(FAST_CONFIGS - {p.stem for p in fast})
    assert {_task_of(p) for p in fast} == {_task_of(p) for p in POLICY_CONFIGS}
    assert {_method_of(p) for p in fast} == {_method_of(p) for p in POLICY_CONFIGS}


@pytest.mark.parametrize(
    "path",
    [p if p.stem in FAST_CONFIGS else pytest.param(p, marks=pytest.mark.slow) for p in POLICY_CONFIGS],
    ids=lambda p: p.stem,
)
def test_every_config_runs_fast_dev_run(path, task_data, tmp_path, monkeypatch):
    """Each experiment config trains one step with the CPU overlay on data its own task collected."""
    monkeypatch.chdir(tmp_path)
    task = _task_of(path)
    c = cli(
        [
            "fit",
            "--config",
            str(path),
            "--config",
            str(CONFIGS / "cpu.yaml"),
            "--trainer.fast_dev_run=true",
            "--trainer.logger=false",
            f"--data.init_args.data_dir={task_data(task)}",
        ],
        run=True,
    )
    assert c.trainer.state.finished and c.datamodule.spec["task"] == task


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


@pytest.mark.parametrize(
    "config, ckpt_dir",
    [("box_in_bin_act.yaml", "checkpoints"), ("mae/box_in_bin.yaml", "runs/mae/box_in_bin")],
    ids=["policy", "mv_mae"],
)
def test_a_crashed_run_resumes_from_last_after_every_epoch(config, ckpt_dir, bin72, tmp_path, monkeypatch):
    """The configs keep last.ckpt current each epoch (the policy's 100-epoch checkpoints would not,
    nor the MV-MAE's best-val/loss one), so ``--ckpt_path last`` after a crash loses at most the
    epoch it crashed in."""
    import lightning as L
    import torch

    monkeypatch.chdir(tmp_path)

    class Crash(L.Callback):
        def on_train_epoch_start(self, trainer, pl_module):
            if trainer.current_epoch == 2:
                raise RuntimeError("power cut")

    args = [
        "--config",
        str(CONFIGS / config),
        "--config",
        str(overlay(CONFIGS / config)),
        "--trainer.max_epochs=3",
        "--trainer.limit_train_batches=2",
        "--trainer.limit_val_batches=1",
        # the MV-MAE logs its learning rate, so it needs a logger (its checkpoints have a dirpath)
        "--trainer.logger=false" if ckpt_dir == "checkpoints" else "--trainer.logger=CSVLogger",
        f"--trainer.default_root_dir={tmp_path}",
        f"--data.init_args.data_dir={bin72}",
    ]
    c = cli(args)  # instantiated only: the crash is added before fitting
    c.trainer.callbacks.append(Crash())
    with pytest.raises(RuntimeError, match="power cut"):
        c.trainer.fit(c.model, datamodule=c.datamodule)
    last = tmp_path / ckpt_dir / "last.ckpt"
    saved = torch.load(last, map_location="cpu", weights_only=False)
    assert (saved["epoch"], saved["global_step"]) == (1, 4)  # both finished epochs, 2 steps each
    if config == "box_in_bin_act.yaml":
        assert not [p.name for p in last.parent.glob("*.ckpt") if p != last]  # no 100-epoch save yet
    done = cli(["fit", *args, "--ckpt_path=last"], run=True)
    assert done.trainer.current_epoch == 3 and done.trainer.global_step == 6


@pytest.mark.parametrize("path", MAE_CONFIGS, ids=lambda p: p.stem)
def test_every_mae_config_runs_fast_dev_run(path, task_data, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # its ModelCheckpoint and logger write relative to the working directory
    c = cli(
        [
            "fit",
            "--config",
            str(path),
            "--config",
            str(CONFIGS / "mae" / "cpu.yaml"),
            "--trainer.fast_dev_run=true",
            f"--data.init_args.data_dir={task_data(_task_of(path))}",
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


def _selector_width(c) -> int | None:
    return None if c.model.selector is None else c.model.selector.sel.shape[-1]


def test_cpu_overlay_sizes_the_selector_of_mae_select_only(tmp_path, monkeypatch):
    """configs/cpu.yaml shrinks MAE-Select's selector; a fixed-view baseline stays without one; a
    flag after the overlay still wins; a selector named together with fixed views is still refused."""
    monkeypatch.chdir(tmp_path)
    base = ["--config", str(CONFIGS / "cpu.yaml"), "--trainer.logger=false"]
    select = cli(["--config", str(CONFIGS / "box_in_bin_mae_select.yaml"), *base])
    dp = cli(["--config", str(CONFIGS / "box_in_bin_dp.yaml"), *base])
    wider = cli(
        ["--config", str(CONFIGS / "box_in_bin_mae_select.yaml"), *base,
         "--model.init_args.selector.init_args.hidden=32"]
    )  # fmt: skip
    assert dp.model.selector is None and dp.model.views == ["top", "left"]
    assert (_selector_width(select), _selector_width(wider)) == (64, 32)
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert count(select.model.selector) < 2 * count(select.model.decoder)  # 1.9 M before the overlay did
    with pytest.raises(ValueError, match="views must be null with a selector"):
        cli(["--config", str(CONFIGS / "box_in_bin_mae_select.yaml"), *base, "--model.init_args.views=[top]"])
