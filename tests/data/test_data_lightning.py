"""The data module inside real Lightning loops, and prepare_data generating data with the real expert."""

from __future__ import annotations

import json

import lightning.pytorch as pl
import pytest
import torch

from maeselect.data import ChunkDataModule, DatasetError
from maeselect.normalize import Normalizer


class ContractChecker(pl.LightningModule):
    """A minimal model: checks the batch contract and regresses actions from qpos and mean pixels."""

    def __init__(self, spec: dict, stats: dict):
        super().__init__()
        self.spec = spec
        self.normalizer = Normalizer(stats, mode="minmax")
        self.head = torch.nn.Linear(spec["state_dim"] + 1, spec["chunk_size"] * spec["action_dim"])
        self.seen = {"train": 0, "val": 0}

    def _step(self, batch, split: str):
        s = self.spec
        b, v, c = len(batch["t"]), len(s["cameras"]), s["crop_size"]
        assert batch["images"].shape == (b, v, 3, c, c) and batch["images"].dtype == torch.uint8
        assert batch["next_images"].shape == (b, v, 3, c, c)
        assert batch["actions"].shape == (b, s["chunk_size"], s["action_dim"])
        assert batch["qpos"].shape == (b, s["state_dim"]) and batch["is_pad"].shape == (b, s["chunk_size"])
        pixels = batch["images"].float().div(255).mean(dim=(1, 2, 3, 4))[:, None]
        qpos = self.normalizer.normalize("qpos", batch["qpos"])
        target = self.normalizer.normalize("action", batch["actions"]).flatten(1)
        loss = torch.nn.functional.mse_loss(self.head(torch.cat([qpos, pixels], 1)), target)
        self.seen[split] += b
        return loss

    def training_step(self, batch, _):
        return self._step(batch, "train")

    def validation_step(self, batch, _):
        self._step(batch, "val")

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.01)


def fit(dm: ChunkDataModule, tmp_path, **trainer_kwargs) -> ContractChecker:
    trainer = pl.Trainer(accelerator="cpu", max_epochs=1, logger=False, enable_checkpointing=False,
                         enable_progress_bar=False, enable_model_summary=False, default_root_dir=tmp_path,
                         num_sanity_val_steps=0,
                         **trainer_kwargs)
    # The model needs spec and stats, which exist after setup; Lightning calls both hooks again (no-ops).
    dm.prepare_data()
    dm.setup("fit")
    model = ContractChecker(dm.spec, dm.stats)
    trainer.fit(model, datamodule=dm)
    return model


@pytest.mark.parametrize("val_fraction", [0.0, 0.5])
def test_fit_loop_with_and_without_validation(tmp_path, episodes, val_fraction):
    data = episodes.write_dataset(tmp_path / "data", [10, 12, 9, 11])
    dm = ChunkDataModule(str(data), ["top", "left"], chunk_size=3, image_size=16, crop_size=12,
                         batch_size=4, num_workers=0, val_fraction=val_fraction)
    model = fit(dm, tmp_path, limit_train_batches=3)
    assert model.seen["train"] == 12
    if val_fraction:
        assert model.seen["val"] == len(dm.val_set) > 0
    else:
        assert model.seen["val"] == 0 and dm.val_set is None


def test_prepare_data_generates_missing_data_with_the_expert(tmp_path):
    data = tmp_path / "generated"
    dm = ChunkDataModule(str(data), ["top", "left"], chunk_size=20, image_size=16, batch_size=8,
                         num_workers=0, val_fraction=0.5, task="box_in_bin", episodes=2, collect_seed=3,
                         collect_workers=1)
    model = fit(dm, tmp_path, limit_train_batches=2, limit_val_batches=1)
    files = sorted(p.name for p in data.glob("*.hdf5"))
    assert files == ["episode_000003.hdf5", "episode_000004.hdf5"]
    meta = json.loads((data / "meta.json").read_text())
    assert meta["task"] == "box_in_bin" and meta["cameras"] == ["top", "left"] and meta["image_size"] == 16
    assert dm.spec["task"] == "box_in_bin" and dm.spec["state_dim"] == meta["state_dim"]
    assert dm.spec["action_dim"] == meta["action_dim"] and dm.spec["fps"] == meta["fps"]
    assert model.seen["train"] == 16 and model.seen["val"] == 8
    assert (data / "stats.json").exists()
    # A second module finds the data and does not collect again.
    before = {p: p.stat().st_mtime_ns for p in data.glob("*.hdf5")}
    again = ChunkDataModule(str(data), ["top", "left"], chunk_size=20, image_size=16, task="box_in_bin",
                            num_workers=0)
    again.prepare_data()
    assert before == {p: p.stat().st_mtime_ns for p in data.glob("*.hdf5")}


def test_prepare_data_resumes_an_interrupted_collection(tmp_path):
    data = tmp_path / "resumed"
    args = dict(chunk_size=10, image_size=16, num_workers=0, task="box_in_bin", collect_workers=1)
    ChunkDataModule(str(data), ["top", "left"], episodes=1, **args).prepare_data()
    meta = json.loads((data / "meta.json").read_text())
    meta["complete"] = False  # what a killed `collect` leaves behind
    (data / "meta.json").write_text(json.dumps(meta))
    with pytest.warns(UserWarning, match="interrupted"):
        no_task = {k: v for k, v in args.items() if k != "task"}
        ChunkDataModule(str(data), ["top", "left"], **no_task).prepare_data()
    dm = ChunkDataModule(str(data), ["top", "left"], episodes=2, **args)
    dm.prepare_data()
    assert len(dm.episode_paths) == 2 and json.loads((data / "meta.json").read_text())["complete"] is True
    # A complete but shorter collection is extended to the episodes asked for, keeping what is there.
    before = {p.name: p.stat().st_mtime_ns for p in data.glob("*.hdf5")}
    more = ChunkDataModule(str(data), ["top", "left"], episodes=3, **args)
    more.prepare_data()
    assert len(more.episode_paths) == 3 and json.loads((data / "meta.json").read_text())["complete"] is True
    assert all(p.stat().st_mtime_ns == before[p.name] for p in data.glob("*.hdf5") if p.name in before)


def test_episodes_keeps_the_first_n_and_refuses_too_few(tmp_path, episodes):
    """``episodes`` is the number of demonstrations trained on, not only the number generated."""
    data = episodes.write_dataset(tmp_path / "data", [10, 12, 9, 11, 10])
    args = dict(chunk_size=3, image_size=16, batch_size=4, num_workers=0, val_fraction=0.5)
    dm = ChunkDataModule(str(data), ["top", "left"], episodes=2, **args)
    with pytest.warns(UserWarning, match="holds 5 episodes; training on the first 2"):
        dm.setup("fit")
    assert [p.name for p in dm.episode_paths] == ["episode_000000.hdf5", "episode_000001.hdf5"]
    assert sorted(dm.train_ids + dm.val_ids) == [0, 1]
    assert len(dm.train_set) + len(dm.val_set) == (10 - 3) + (12 - 3)  # pairs: t + T < L
    stats_files = json.loads((data / "stats.json").read_text())["key"]["train_episodes"]
    assert [f[0] for f in stats_files] == [dm.episode_paths[i].name for i in dm.train_ids]

    everything = ChunkDataModule(str(data), ["top", "left"], **args)  # episodes: null = all of them
    everything.setup("fit")
    assert len(everything.episode_paths) == 5

    with pytest.raises(DatasetError, match=r"holds 5 episode\(s\) but data.init_args.episodes = 6.*task"):
        ChunkDataModule(str(data), ["top", "left"], episodes=6, **args).setup("fit")
    with pytest.raises(ValueError, match="episodes must be an integer >= 1"):
        ChunkDataModule(str(data), ["top", "left"], episodes=0, **args)
