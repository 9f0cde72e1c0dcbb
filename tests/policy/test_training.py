"""Real Lightning runs of the policy module on real collected demonstrations: the two stages, their
resume, and the policy object from a checkpoint."""

from __future__ import annotations

import lightning as L
import numpy as np
import pytest
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from policy_parts import TINY_MAE, collect_bin, make_module  # noqa: F401
from policy_parts import bin_datamodule as datamodule
from policy_parts import bin_module as sim_module
from policy_parts import tiny_trainer as trainer

from maeselect.checkpoints import CheckpointError
from maeselect.contract import Observation
from maeselect.policy import CheckpointPolicy

SIZE = 32


@pytest.fixture(scope="session")
def bin_data(tmp_path_factory):
    return collect_bin(tmp_path_factory.mktemp("box_in_bin"))


class StageRecorder(L.Callback):
    def __init__(self):
        self.stages, self.frozen = [], []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if batch_idx:
            return
        self.stages.append(int(pl_module.stage))
        self.frozen.append(not any(p.requires_grad for p in pl_module.selector.parameters()))


def test_stage_two_starts_at_half_the_epochs_and_survives_resume(bin_data, tmp_path):
    L.seed_everything(0)
    rec = StageRecorder()
    ckpt = ModelCheckpoint(dirpath=tmp_path / "ck", save_top_k=-1, every_n_epochs=1, filename="{epoch}")
    trainer(tmp_path, 4, [rec, ckpt]).fit(sim_module(), datamodule(bin_data))
    assert rec.stages == [1, 1, 2, 2]
    assert rec.frozen == [True, True, False, False]
    # Resumed from the end of epoch 2 (already stage two): it stays in stage two.
    rec2 = StageRecorder()
    trainer(tmp_path, 4, [rec2]).fit(
        sim_module(), datamodule(bin_data), ckpt_path=tmp_path / "ck" / "epoch=2.ckpt", weights_only=False
    )
    assert rec2.stages == [2] and rec2.frozen == [False]
    # Resumed from the end of epoch 0: epoch 1 is stage one, then it switches on time.
    rec3 = StageRecorder()
    trainer(tmp_path, 4, [rec3]).fit(
        sim_module(), datamodule(bin_data), ckpt_path=tmp_path / "ck" / "epoch=0.ckpt", weights_only=False
    )
    assert rec3.stages == [1, 2, 2]


@pytest.mark.parametrize(
    "per_view",
    [{}, {"decoder_per_view": True}, {"decoder_per_view": True, "phi_per_view": True}],
    ids=["one_decoder", "decoder_per_view", "decoder_and_phi_per_view"],
)
def test_checkpoint_policy_roundtrip(bin_data, tmp_path, per_view):
    L.seed_everything(0)
    dm = datamodule(bin_data)
    t = trainer(tmp_path, 1)
    module = sim_module(**per_view)
    t.fit(module, dm)
    path = tmp_path / "policy.ckpt"
    t.save_checkpoint(path)
    # Normalisation statistics travel inside the checkpoint.
    state = torch.load(path, weights_only=False)["state_dict"]
    assert torch.allclose(state["normalizer.qpos_offset"], module.normalizer.qpos_offset)
    # With a decoder (a phi) per camera every camera's copy is saved.
    assert any(k.startswith("decoder.heads.1.") for k in state) == bool(per_view)
    assert any(k.startswith("observation.copies.1.mae.") for k in state) == ("phi_per_view" in per_view)
    if per_view:
        obs = "mae_per_view" if "phi_per_view" in per_view else "mae"
        assert module.method == f"{obs}/diffusion_per_view/select"

    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    qpos = rng.normal(size=7)
    outs = []
    for _ in range(2):
        policy = CheckpointPolicy.from_checkpoint(path, seed=3)
        first = policy.reset(seed=11)
        assert len(first) == 1 and first[0] in ("top", "left")
        out = policy.act(Observation({first[0]: frame}, qpos))
        assert out.actions.shape == (20, 7) and np.isfinite(out.actions).all()
        assert len(out.next_views) == 1 and out.next_views[0] in ("top", "left")
        outs.append((first, out.actions, out.next_views))
    assert outs[0][0] == outs[1][0] and outs[0][2] == outs[1][2]
    np.testing.assert_array_equal(outs[0][1], outs[1][1])
    assert policy.train_seeds is not None and set(policy.train_seeds) >= {0}


def test_policy_refuses_foreign_checkpoints(tmp_path):
    torch.save(
        {"state_dict": {}, "hyper_parameters": {"_class_path": "maeselect.pretrain.MAEPretrainModule"}},
        tmp_path / "mae.ckpt",
    )
    with pytest.raises(CheckpointError, match="not a policy checkpoint"):
        CheckpointPolicy.from_checkpoint(tmp_path / "mae.ckpt")
    torch.save(
        {"state_dict": {"normalizer.fitted": torch.tensor(False)}, "hyper_parameters": {"decoder": 1}},
        tmp_path / "nostats.ckpt",
    )
    with pytest.raises(CheckpointError, match="normalisation"):
        CheckpointPolicy.from_checkpoint(tmp_path / "nostats.ckpt")
    with pytest.raises(CheckpointError, match="does not exist"):
        CheckpointPolicy.from_checkpoint(tmp_path / "missing.ckpt")


def test_validation_measures_every_camera_a_selecting_policy_can_see(bin_data, tmp_path):
    L.seed_everything(0)
    dm = datamodule(bin_data)
    t = trainer(tmp_path, 1)
    module = sim_module(objective="counterfactual", freeze_mae=True, context_cache=True)
    t.fit(module, dm)
    m = t.callback_metrics
    per_cam = [float(m[f"val/action_l1/{cam}"]) for cam in ("top", "left")]
    assert all(np.isfinite(per_cam)) and all(v > 0 for v in per_cam)
    # The overall figure is the mean over both cameras' (equally many) errors, aggregated by torchmetrics.
    assert float(m["val/action_l1"]) == pytest.approx(sum(per_cam) / 2, rel=1e-5)
    # The context cache filled while training a frozen MV-MAE, and validation reused its contexts.
    assert module.observation.cache_bytes() > 0
