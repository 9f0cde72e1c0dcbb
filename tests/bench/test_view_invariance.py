"""bench/view_invariance.py on a tiny MV-MAE pretrained for a few real steps on real box_in_bin
demonstrations, measured on fresh expert episodes replayed in the real simulator."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from bench import view_invariance
from maeselect.models.mvmae import MVMAE
from maeselect.pretrain import MAEPretrainModule
from maeselect.sim.collect import collect

TASK = "box_in_bin"
CAMERAS = ["top", "left"]
SIZE = 32


@pytest.fixture(scope="module")
def mae_ckpt(tmp_path_factory) -> Path:
    from maeselect.data import ChunkDataModule

    root = tmp_path_factory.mktemp("view_invariance")
    collect(TASK, root / "data", 2, cameras=CAMERAS, image_size=SIZE, workers=1, progress=False)
    dm = ChunkDataModule(
        str(root / "data"), cameras=CAMERAS, chunk_size=4, image_size=SIZE, batch_size=8, num_workers=0,
        val_fraction=0.5, pairs=False,
    )  # fmt: skip
    torch.manual_seed(0)
    mae = MVMAE(
        2, image_size=SIZE, patch_size=8, embed_dim=32, depth=1, num_heads=2, decoder_embed_dim=32,
        decoder_depth=1, decoder_num_heads=2, state_dim=7, mask_ratio=0.75, loss_on="all",
    )  # fmt: skip
    module = MAEPretrainModule(mae, cameras=CAMERAS, image_log_every_n_epochs=0)
    trainer = pl.Trainer(
        max_epochs=1, limit_train_batches=3, limit_val_batches=1, accelerator="cpu", default_root_dir=root,
        enable_progress_bar=False, logger=False, enable_checkpointing=False,
    )  # fmt: skip
    trainer.fit(module, datamodule=dm)
    path = root / "mae.ckpt"
    trainer.save_checkpoint(path)
    return path


def test_main_writes_every_figure(mae_ckpt, tmp_path):
    out = tmp_path / "vi.json"
    argv = [
        "--mae-ckpt",
        str(mae_ckpt),
        "--task",
        TASK,
        "--episodes",
        "2",
        "--steps",
        "0,40",
        "--out",
        str(out),
    ]
    assert view_invariance.main(argv) == 0
    r = json.loads(out.read_text())
    assert r["task"] == TASK and r["cameras"] == CAMERAS and r["episodes"] == 2 and r["steps"] == [0, 40]
    assert r["seeds"] == [900000, 900001]
    assert r["mae_sha256"] == hashlib.sha256(mae_ckpt.read_bytes()).hexdigest()
    assert r["command"].startswith("python -m bench view_invariance --mae-ckpt")
    for key in view_invariance.DISTANCES:
        assert r[key] > 0, key  # an MV-MAE whose context reads its inputs: every change moves it
    assert r["ratio"] == pytest.approx(r["cross_camera"] / r["cross_episode"], rel=2e-3)
    assert set(r["per_block_ratio"]) == set(CAMERAS)
    readouts = {"all", "block_top", "block_left", "mean_pooled", "view_mean"}
    assert set(r["readouts"]) == readouts
    for name, t in r["readouts"].items():
        assert all(t[k] >= 0 for k in view_invariance.DISTANCES), name
        assert set(t["per_camera"]) == set(CAMERAS)
    assert r["per_block_ratio"]["top"] == r["readouts"]["block_top"]["ratio"]
    assert r["mean_pooled_ratio"] == r["readouts"]["mean_pooled"]["ratio"]


def test_identical_inputs_give_zero(mae_ckpt):
    # The same seed twice: the simulator and the MV-MAE are deterministic, so the two "episodes" match.
    r = view_invariance.measure(mae_ckpt, TASK, seeds=[900000, 900000], steps=[0, 20])
    assert r["cross_episode"] == 0 and r["cross_image"] == 0 and r["cross_state"] == 0
    assert r["ratio"] is None  # no ratio to a zero distance
    assert r["cross_camera"] > 0 and r["cross_frame"] > 0


def test_bad_input_is_named(mae_ckpt, tmp_path):
    with pytest.raises(SystemExit):
        view_invariance.main(["--mae-ckpt", str(tmp_path / "none.ckpt"), "--task", TASK])
    with pytest.raises(SystemExit):
        view_invariance.main(["--mae-ckpt", str(mae_ckpt), "--task", "box_in_the_sea"])
    with pytest.raises(ValueError, match="--steps 'x:y'"):
        view_invariance.parse_steps("x:y")
    with pytest.raises(ValueError, match="at least two steps"):
        view_invariance.parse_steps("5")
    with pytest.raises(ValueError, match="past box_in_bin's 300 steps"):
        view_invariance.measure(mae_ckpt, TASK, seeds=[900000, 900001], steps=[0, 400])
