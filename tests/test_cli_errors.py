"""The errors a user meets on day one end in a few lines that say what to run (issue 47).

Each test runs the real ``cli.py`` in a subprocess from an empty folder (a fresh clone has no runs/
and no data/) and counts the lines it prints."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def run_cli(*args: str, cwd: Path, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "cli.py"), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1", "MAESELECT_TRACEBACK": "", **env},
    )


def lines_of(rc: subprocess.CompletedProcess) -> list[str]:
    return (rc.stdout + rc.stderr).strip().splitlines()


def test_a_missing_mv_mae_checkpoint_names_the_pretraining_command(tmp_path):
    rc = run_cli("fit", "--config", str(CONFIGS / "act_insertion.yaml"), cwd=tmp_path)
    out = lines_of(rc)
    assert rc.returncode == 1 and len(out) <= 5, out
    text = "\n".join(out)
    assert "MV-MAE checkpoint runs/mae/insertion/last.ckpt does not exist" in text
    assert "python cli.py fit --config " in text and "configs/mae/insertion.yaml" in text
    assert "--model.init_args.mae_ckpt=null" in text
    assert "Traceback" not in text


def test_the_traceback_on_request(tmp_path, monkeypatch):
    """In-process (the message is built before any work, so the subprocess above is enough once)."""
    import pytest

    import cli
    from maeselect.train import MissingInputError

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MAESELECT_TRACEBACK", "")  # restored after the test: cli.main sets it
    with pytest.raises(MissingInputError, match="runs/mae/insertion/last.ckpt does not exist"):
        cli.main(["fit", "--config", str(CONFIGS / "act_insertion.yaml"), "--traceback"])


def test_a_missing_data_folder_names_the_collect_command(tmp_path):
    rc = run_cli(
        "fit",
        "--config", str(CONFIGS / "box_in_bin_dp.yaml"),
        "--config", str(CONFIGS / "cpu.yaml"),
        "--data.init_args.task=null",
        cwd=tmp_path,
    )  # fmt: skip
    out = lines_of(rc)
    assert rc.returncode == 1 and len(out) <= 5, out
    text = "\n".join(out)
    assert "data folder data/box_in_bin does not exist" in text
    assert "python cli.py collect --task box_in_bin --episodes 50 --out data/box_in_bin" in text
    assert not (tmp_path / "data").exists() and not (tmp_path / "runs").exists()


def test_a_misspelt_option_names_the_closest_valid_ones(tmp_path):
    rc = run_cli(
        "fit",
        "--config", str(CONFIGS / "box_in_bin_dp.yaml"),
        "--config", str(CONFIGS / "cpu.yaml"),
        "--trainer.max_epohcs=3",
        cwd=tmp_path,
    )  # fmt: skip
    out = lines_of(rc)
    assert rc.returncode == 2 and len(out) <= 8, out
    assert "unknown option trainer.max_epohcs" in out[0]
    assert "--trainer.max_epochs" in "\n".join(out) and "usage:" not in "\n".join(out)


def test_a_misspelt_class_argument_in_a_config_file(tmp_path, monkeypatch, capsys):
    """Matched against that class's parameters, and said to be in a config file (in-process)."""
    from maeselect import train

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MAESELECT_TRACEBACK", "")  # restored after the test: cli.main sets it
    typo = tmp_path / "typo.yaml"
    typo.write_text("model:\n  init_args:\n    decoder:\n      init_args: {layerz: 2}\n")
    argv = ["fit", "--config", str(CONFIGS / "box_in_bin_mae_select.yaml"), "--config", str(typo)]
    assert train.main(argv) == 2
    out = capsys.readouterr().err.strip().splitlines()
    assert len(out) <= 8, out
    assert "unknown option model.init_args.decoder.init_args.layerz (in a --config file)" in out[0]
    assert "--model.init_args.decoder.init_args.layers" in out[1]
