"""MV-MAE pretraining on real rendered frames: the loss drops, the LightningModule runs real loops,
checkpoints load back by path, and the configs parse.

The data is a tiny real MuJoCo scene (a red box and a blue cylinder sliding on a checkered floor,
seen by a ``top`` and a ``left`` camera) rendered with :class:`maeselect.sim.base.Renderer` and
written as ACT-layout HDF5 episodes, read back by the real :class:`maeselect.data.ChunkDataModule`.
The two views show the same object positions, so one view tells the decoder about the other.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import lightning.pytorch as pl
import mujoco
import numpy as np
import pytest
import torch
import yaml

from maeselect.checkpoints import CheckpointError
from maeselect.models.mvmae import MVMAE
from maeselect.models.pretrained import load_mvmae
from maeselect.pretrain import MAEPretrainModule, warmup_cosine
from maeselect.sim.base import Renderer
from maeselect.sim.registry import TASKS as REGISTRY

ROOT = Path(__file__).resolve().parents[1]
CAMERAS = ("top", "left")
SCENE = """
<mujoco model="two_objects">
  <visual><global offwidth="64" offheight="64"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.75 0.75 0.7" rgb2="0.6 0.6 0.55"
             width="64" height="64"/>
    <material name="floor" texture="grid" texrepeat="4 4"/>
  </asset>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
    <geom type="plane" size="0.5 0.5 0.01" material="floor"/>
    <camera name="top" pos="0 0 1.0" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <camera name="left" pos="0 -0.9 0.45" xyaxes="1 0 0 0 0.45 0.9" fovy="45"/>
    <body name="red">
      <joint name="red_x" type="slide" axis="1 0 0"/><joint name="red_y" type="slide" axis="0 1 0"/>
      <geom type="box" size="0.06 0.06 0.06" pos="0 0 0.06" rgba="0.9 0.15 0.15 1"/>
    </body>
    <body name="blue">
      <joint name="blue_x" type="slide" axis="1 0 0"/><joint name="blue_y" type="slide" axis="0 1 0"/>
      <geom type="cylinder" size="0.05 0.1" pos="0 0 0.1" rgba="0.15 0.3 0.9 1"/>
    </body>
  </worldbody>
</mujoco>
"""
STATE_DIM = 4  # the two objects' (x, y): the "joint state" of this scene
RANGE = 0.3


def render(qpos: np.ndarray, size: int) -> np.ndarray:
    """Frames of the scene at each state: qpos (N, 4) -> (N, V, size, size, 3) uint8."""
    model = mujoco.MjModel.from_xml_string(SCENE)
    data = mujoco.MjData(model)
    renderer = Renderer(model)
    try:
        frames = []
        for q in qpos:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            frames.append(np.stack([renderer.render(data, cam, size) for cam in CAMERAS]))
        return np.stack(frames)
    finally:
        renderer.close()


def write_episodes(directory: Path, episodes: int, length: int, size: int, seed: int = 0) -> Path:
    """ACT-layout episodes in which both objects slide in straight lines between random points."""
    rng = np.random.default_rng(seed)
    directory.mkdir(parents=True, exist_ok=True)
    for ep in range(episodes):
        start, end = rng.uniform(-RANGE, RANGE, (2, STATE_DIM))
        qpos = start + np.linspace(0, 1, length)[:, None] * (end - start)
        frames = render(qpos, size)
        action = np.concatenate([qpos[1:], qpos[-1:]])
        with h5py.File(directory / f"episode_{ep:06d}.hdf5", "w") as f:
            f.attrs["sim"] = True
            f.attrs["task"] = "two_objects"
            f.attrs["seed"] = seed + ep
            f.attrs["success"] = True
            f["observations/qpos"] = qpos.astype(np.float32)
            f["observations/qvel"] = np.zeros_like(qpos, dtype=np.float32)
            f["action"] = action.astype(np.float32)
            for v, cam in enumerate(CAMERAS):
                f[f"observations/images/{cam}"] = frames[:, v]
    return directory


@pytest.fixture(autouse=True)
def one_thread():
    """One intra-op thread: on the shared 2-core machines two threads of tiny kernels spin against
    other processes (measured: 80 training steps took 1.6 s on one thread, 30 s on two under load)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny_mae(size: int, **kwargs) -> MVMAE:
    args = dict(
        image_size=size,
        patch_size=8,
        embed_dim=64,
        depth=2,
        num_heads=4,
        decoder_embed_dim=64,
        decoder_depth=1,
        decoder_num_heads=4,
        state_dim=STATE_DIM,
        mask_ratio=0.75,
        loss_on="all",
    )
    args.update(kwargs)
    return MVMAE(len(CAMERAS), **args)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return write_episodes(tmp_path_factory.mktemp("two_objects"), episodes=4, length=12, size=32)


def datamodule(data_dir: Path, **kwargs):
    from maeselect.data import ChunkDataModule

    args = dict(
        cameras=list(CAMERAS),
        chunk_size=4,
        image_size=32,
        batch_size=8,
        num_workers=0,
        val_fraction=0.25,
        pairs=False,
    )
    args.update(kwargs)
    return ChunkDataModule(str(data_dir), **args)


def test_reconstruction_loss_drops_on_rendered_frames():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    qpos = rng.uniform(-RANGE, RANGE, (128, STATE_DIM))
    frames = torch.from_numpy(render(qpos, 32)).permute(0, 1, 4, 2, 3).float() / 255
    q = torch.from_numpy(qpos / RANGE).float()
    train_x, train_q, test_x, test_q = frames[:96], q[:96], frames[96:], q[96:]
    mae = tiny_mae(32)
    opt = torch.optim.AdamW(mae.parameters(), lr=3e-3, weight_decay=0.0)

    def held_out_loss() -> float:
        with torch.no_grad():
            return mae(test_x, test_q, generator=torch.Generator().manual_seed(1)).loss.item()

    start = held_out_loss()
    g = torch.Generator().manual_seed(0)
    for _ in range(80):
        idx = torch.randint(0, len(train_x), (16,), generator=g)
        loss = mae(train_x[idx], train_q[idx]).loss
        opt.zero_grad()
        loss.backward()
        opt.step()
    end = held_out_loss()
    # Predicting each view's mean colour everywhere, knowing nothing of the scene, scores this:
    colour_baseline = (test_x - train_x.mean(dim=(0, 3, 4), keepdim=True)).pow(2).mean().item()
    assert end < 0.1 * start, (start, end)
    assert end < 0.8 * colour_baseline, (end, colour_baseline)


def test_fast_dev_run_logs_images_and_checkpoint_reloads(dataset, tmp_path):
    dm = datamodule(dataset)
    module = MAEPretrainModule(
        tiny_mae(32), cameras=list(CAMERAS), image_log_every_n_epochs=1, image_log_samples=2
    )
    trainer = pl.Trainer(
        fast_dev_run=True, accelerator="cpu", default_root_dir=tmp_path, enable_progress_bar=False
    )
    trainer.fit(module, datamodule=dm)
    assert torch.isfinite(trainer.callback_metrics["train/loss"])
    assert "val/loss" in trainer.callback_metrics
    # fast_dev_run has no logger: the grid goes to default_root_dir/images.
    pngs = list((tmp_path / "images").glob("reconstruction_epoch*.png"))
    assert len(pngs) == 1 and pngs[0].stat().st_size > 1000
    # The qpos normaliser came from the data's statistics and is a buffer of the module.
    stats = dm.stats["qpos"]
    expected = (torch.tensor(stats["max"]) + torch.tensor(stats["min"])) / 2
    assert torch.allclose(module.normalizer.qpos_offset, expected)

    ckpt = tmp_path / "mae.ckpt"
    trainer.save_checkpoint(ckpt)
    mae = load_mvmae(ckpt)
    assert mae.config == module.mae.config
    for (name, a), (_, b) in zip(mae.state_dict().items(), module.mae.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    # Lightning's own loader rebuilds the module, normaliser included, without the dataset.
    again = MAEPretrainModule.load_from_checkpoint(ckpt)
    assert torch.equal(again.normalizer.qpos_offset, module.normalizer.qpos_offset)
    assert again.cameras == list(CAMERAS)


def test_load_mvmae_refuses_other_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_mvmae(tmp_path / "missing.ckpt")
    other = tmp_path / "other.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(1)}, "epoch": 0}, other)
    with pytest.raises(CheckpointError, match="not an MV-MAE pretraining checkpoint"):
        load_mvmae(other)
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_mvmae(junk)


def test_setup_checks_the_data_against_the_model(dataset):
    trainer = pl.Trainer(fast_dev_run=True, accelerator="cpu", logger=False, enable_progress_bar=False)
    with pytest.raises(ValueError, match="state_dim: 4"):
        trainer.fit(MAEPretrainModule(tiny_mae(32, state_dim=7)), datamodule=datamodule(dataset))
    with pytest.raises(ValueError, match="image_size"):
        trainer.fit(MAEPretrainModule(tiny_mae(16)), datamodule=datamodule(dataset))
    with pytest.raises(ValueError, match="num_views"):
        MAEPretrainModule(tiny_mae(32), cameras=["top", "left", "front"])
    loader = torch.utils.data.DataLoader([{"images": torch.zeros(2, 3, 32, 32, dtype=torch.uint8)}])
    trainer = pl.Trainer(fast_dev_run=True, accelerator="cpu", logger=False, enable_progress_bar=False)
    with pytest.raises(RuntimeError, match="needs trainer.datamodule.stats"):
        trainer.fit(MAEPretrainModule(tiny_mae(32)), train_dataloaders=loader)


def test_warmup_then_cosine():
    f = warmup_cosine(warmup_steps=4, total_steps=14, min_ratio=0.1)
    assert [f(s) for s in range(4)] == [0.25, 0.5, 0.75, 1.0]
    assert f(4) == pytest.approx(1.0)
    assert f(9) == pytest.approx(0.1 + 0.9 * 0.5)
    assert f(14) == pytest.approx(0.1)
    values = [f(s) for s in range(4, 15)]
    assert all(a >= b for a, b in zip(values, values[1:], strict=False))


TASKS = tuple(sorted(REGISTRY))
RLBENCH = ("phone_on_base", "pick_up_cup", "take_umbrella", "unplug_charger")  # chunk T = 20 in the paper
QUIET = ["--trainer.logger=false", "--trainer.enable_progress_bar=false"]


def cli(configs: list[str], overrides: dict[str, str] | None = None):
    """The project's Lightning CLI (maeselect.train: subclass mode, data -> model links), not run."""
    from maeselect.train import build_cli

    args = [a for name in configs for a in ("--config", str(ROOT / "configs" / "mae" / name))]
    args += QUIET + [f"--{k}={v}" for k, v in (overrides or {}).items()]
    return build_cli(args, run=False)


@pytest.mark.parametrize("task", TASKS)
def test_task_configs_carry_the_paper_values(task, tmp_path):
    raw = yaml.safe_load((ROOT / "configs" / "mae" / f"{task}.yaml").read_text())
    data = raw["data"]["init_args"]
    assert data["batch_size"] == 128 and raw["trainer"]["max_epochs"] == 100
    from maeselect.sim.registry import task_class

    assert data["task"] == task and data["data_dir"] == f"data/{task}"
    from maeselect.sim.view_suite import SUITE

    suite = task in SUITE  # the view-choice tasks: short chunks, every camera, all but one masked
    assert data["chunk_size"] == (20 if task in RLBENCH or suite else 100)
    assert data["cameras"] == list(task_class(task).default_cameras)
    assert raw["trainer"]["callbacks"][0]["init_args"]["dirpath"] == f"runs/mae/{task}"
    built = cli([f"{task}.yaml"], {"trainer.default_root_dir": str(tmp_path)})
    mae, module = built.model.mae, built.model
    assert (mae.image_size, mae.patch_size, mae.encoder_dim, mae.context_dim) == (224, 16, 512, 512)
    views = len(data["cameras"])
    masked = views - 1 if suite else 1
    sizes = (len(mae.blocks), len(mae.decoder_blocks), mae.mask_ratio, mae.masked_views)
    assert sizes == (12, 8, 0.9, masked)
    assert (mae.target, mae.loss_on, mae.num_views) == ("pixels", "all", views if suite else 2)
    assert module.cameras == data["cameras"]  # linked from the data section
    hp = module.hparams
    assert (hp.lr, hp.weight_decay, tuple(hp.betas)) == (1.5e-4, 0.05, (0.9, 0.95)) and hp.warmup_epochs > 0
    # The MV-MAE's state token must match the simulator's joint state.
    assert mae.state_dim == task_class(task).state_dim


def test_cpu_overlay_trains_through_lightning_cli(dataset, tmp_path):
    # The overlaid config, pointed at the rendered scene (4-D state, 32 px frames) and shortened.
    overrides = {
        "data.init_args.data_dir": str(dataset),
        "data.init_args.task": "null",
        "data.init_args.episodes": "null",  # all 4 (the overlay's 6 would be too many: an error)
        "data.init_args.image_size": "32",
        "data.init_args.crop_size": "null",
        "data.init_args.chunk_size": "4",
        "data.init_args.val_fraction": "0.25",
        "model.init_args.mae.init_args.image_size": "32",
        "model.init_args.mae.init_args.state_dim": str(STATE_DIM),
        "trainer.max_epochs": "1",
        "trainer.limit_train_batches": "2",
        "trainer.limit_val_batches": "1",
        "trainer.callbacks": "[]",
        "trainer.enable_checkpointing": "false",
        "trainer.default_root_dir": str(tmp_path),
    }
    built = cli(["box_in_bin.yaml", "cpu.yaml"], overrides)
    mae = built.model.mae
    # From the overlay:
    assert (mae.encoder_dim, len(mae.blocks), len(mae.decoder_blocks), mae.patch_size) == (64, 2, 1, 8)
    assert built.datamodule.batch_size == 16 and built.model.hparams.lr == pytest.approx(2e-3)
    assert mae.mask_ratio == 0.75
    # Kept from the task config, and linked:
    assert (mae.num_views, mae.masked_views, mae.target, mae.loss_on) == (2, 1, "pixels", "all")
    assert built.model.cameras == ["top", "left"]
    built.trainer.fit(built.model, datamodule=built.datamodule)
    assert torch.isfinite(built.trainer.callback_metrics["val/loss"])
    assert built.model.hparams["mae"]["init_args"]["embed_dim"] == 64
    assert list((tmp_path / "images").glob("reconstruction_epoch0000.png"))
    # A checkpoint written under the CLI loads back both ways.
    built.trainer.save_checkpoint(tmp_path / "cli.ckpt")
    loaded, cameras = load_mvmae(tmp_path / "cli.ckpt", with_cameras=True)
    assert loaded.config == mae.config and cameras == ["top", "left"]
    again = MAEPretrainModule.load_from_checkpoint(tmp_path / "cli.ckpt")
    assert again.mae.config == mae.config and again.cameras == ["top", "left"]


def test_linked_image_size_must_match_the_mvmae(tmp_path):
    with pytest.raises(ValueError, match="image_size: 240"):
        cli(
            ["box_in_bin.yaml"],
            {"data.init_args.crop_size": "null", "trainer.default_root_dir": str(tmp_path)},
        )
