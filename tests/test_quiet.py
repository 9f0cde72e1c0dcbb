"""``python cli.py fit`` prints progress and real warnings, not the libraries' known harmless noise
(maeselect/quiet.py): a real run with the default W&B offline logger, in a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bin72(tmp_path_factory) -> Path:
    from maeselect.sim.collect import collect

    out = tmp_path_factory.mktemp("bin72")
    collect("box_in_bin", out, episodes=3, image_size=72, seed=0, workers=1, progress=False)
    return out


def test_fit_output_keeps_progress_and_real_warnings_only(bin72, tmp_path):
    # The suite sets WANDB_SILENT (conftest.py); a user does not, and W&B's warning shows without it.
    env = {k: v for k, v in os.environ.items() if k != "WANDB_SILENT"}
    env.update(WANDB_MODE="offline", OMP_NUM_THREADS="1", COLUMNS="120")
    args = [
        sys.executable, str(ROOT / "cli.py"), "fit",
        "--config", str(ROOT / "configs" / "box_in_bin_dp.yaml"),
        "--config", str(ROOT / "configs" / "cpu.yaml"),
        "--trainer.max_epochs=1",
        "--trainer.limit_train_batches=2",  # below log_every_n_steps (5): Lightning warns, rightly
        "--trainer.limit_val_batches=1",
        f"--data.init_args.data_dir={bin72}",
    ]  # fmt: skip
    out = subprocess.run(args, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-3000:]
    noises = ("💡 Tip", "LeafSpec", "anonymous setting", "TPU available", "to estimate number of stepping")
    for noise in noises:
        assert noise not in text, f"{noise!r} still printed:\n{text}"
    assert "smaller than the logging interval" in text  # a real warning stays
    assert "Epoch 0" in text and "GPU available" in text  # the progress bar and Lightning's device line
    assert "Run data is saved locally" in text  # where W&B put the run
    assert list((tmp_path / "runs" / "wandb").glob("offline-run-*"))
