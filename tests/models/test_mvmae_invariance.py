"""The view-invariance options of the MV-MAE (issue 45): the relative distance, the ``view_mean``
readout of C_t, the cross-view distance and the consistency term of pretraining in a real Lightning fit.
"""

from __future__ import annotations

from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import pytest
import torch

from maeselect.models.mvmae import MVMAE, READOUTS, relative_distance
from maeselect.models.pretrained import load_mvmae, mvmae_from_config
from maeselect.pretrain import MAEPretrainModule
from maeselect.sim.episode_io import Episode, episode_path, write_episode

CAMERAS = ["top", "left"]


def tiny(num_views: int = 2, **kwargs) -> MVMAE:
    args = dict(
        image_size=32, patch_size=8, embed_dim=32, depth=1, num_heads=2, decoder_embed_dim=32,
        decoder_depth=1, decoder_num_heads=2, state_dim=3, mask_ratio=0.75, loss_on="all",
    )  # fmt: skip
    args.update(kwargs)
    return MVMAE(num_views, **args)


def frames(model: MVMAE, b: int = 4, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    s = model.image_size
    return torch.rand(b, model.num_views, 3, s, s, generator=g), torch.randn(b, model.state_dim, generator=g)


def test_relative_distance_is_zero_on_identical_inputs_symmetric_and_scale_free():
    a, b = torch.randn(5, 7, 4), torch.randn(5, 7, 4)
    assert torch.equal(relative_distance(a, a), torch.zeros(5))
    assert torch.allclose(relative_distance(a, b), relative_distance(b, a))
    # Scaling both by 10 leaves it: a model cannot lower it by shrinking its states.
    assert torch.allclose(relative_distance(10 * a, 10 * b), relative_distance(a, b), atol=1e-6)
    assert bool((relative_distance(a, -a) > 1.99).all())


def test_view_mean_readout_is_the_mean_of_the_view_blocks():
    model = tiny().eval()
    x, q = frames(model)
    ids = torch.ones(4, 1, dtype=torch.long)
    full = model.context(x[:, 1:], ids, q)
    assert full.shape == (4, 2 * model.num_patches, 32)
    mean = model.context(x[:, 1:], ids, q, readout="view_mean")
    assert mean.shape == (4, model.num_patches, 32)
    assert torch.allclose(mean, (full[:, : model.num_patches] + full[:, model.num_patches :]) / 2, atol=1e-6)
    # As the model's own option, the same tokens.
    as_option = tiny(context_readout="view_mean").eval()
    as_option.load_state_dict(model.state_dict())
    assert torch.allclose(as_option.context(x[:, 1:], ids, q), mean, atol=1e-6)


def test_readout_defaults_to_the_paper_and_bad_names_list_the_choices():
    old = tiny().config
    old.pop("context_readout")  # a checkpoint written before the option
    assert mvmae_from_config(old).context_readout == "all"
    with pytest.raises(ValueError, match="context_readout 'estimated' is not one of"):
        tiny(context_readout="estimated")
    model = tiny()
    x, q = frames(model)
    with pytest.raises(ValueError, match=r"readout 'pooled' is not one of \('all', 'view_mean'\)"):
        model.context(x[:, :1], torch.zeros(4, 1, dtype=torch.long), q, readout="pooled")
    assert READOUTS == ("all", "view_mean")


def test_cross_view_distance_is_the_contexts_distance_and_training_on_it_lowers_it():
    torch.manual_seed(0)
    model = tiny()
    x, q = frames(model, b=8)
    ids = torch.zeros(8, 1, dtype=torch.long)
    n = model.num_patches
    top, left = model.context(x[:, :1], ids, q), model.context(x[:, 1:], ids + 1, q)
    both = relative_distance(top, left).mean()
    # "seen": each block estimated from the other camera against the block when its camera is seen.
    seen = (
        relative_distance(top[:, n:], left[:, n:]) + relative_distance(left[:, :n], top[:, :n])
    ).mean() / 2
    assert torch.allclose(model.cross_view_distance(x, q, target="both"), both)
    start = model.cross_view_distance(x, q)
    assert torch.allclose(start, seen) and start > 0
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(30):
        loss = model.cross_view_distance(x, q)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert model.cross_view_distance(x, q) < 0.5 * start
    one = tiny(num_views=1)
    y, r = frames(one)
    assert one.cross_view_distance(y, r) == 0
    with pytest.raises(ValueError, match=r"target 'mean' is not one of \('seen', 'both', 'seen_ratio'\)"):
        model.cross_view_distance(x, q, target="mean")


def test_seen_ratio_divides_by_the_spread_between_samples():
    model = tiny()
    x, q = frames(model, b=6)
    n, ids = model.num_patches, torch.zeros(6, 1, dtype=torch.long)
    top, left = model.context(x[:, :1], ids, q)[:, :n], model.context(x[:, 1:], ids + 1, q)[:, n:]
    spread = (relative_distance(top, top.roll(1, 0)) + relative_distance(left, left.roll(1, 0))).mean() / 2
    ratio = model.cross_view_distance(x, q, target="seen_ratio")
    assert torch.allclose(ratio, model.cross_view_distance(x, q, target="seen") / spread, rtol=1e-5)
    with pytest.raises(ValueError, match="at least 2 samples"):
        model.cross_view_distance(x[:1], q[:1], target="seen_ratio")
    # A batch of one frame repeated has no spread: the term blows up instead of reaching 0, so making
    # every context alike cannot pay.
    same = x[:1].expand(6, -1, -1, -1, -1)
    assert model.cross_view_distance(same, q[:1].expand(6, -1), target="seen_ratio") > 1e3


def test_seen_target_detaches_the_seen_views_tokens():
    """The gradient is that of the estimates alone: the seen blocks enter as constants."""
    model = tiny()
    x, q = frames(model)
    n, ids = model.num_patches, torch.zeros(4, 1, dtype=torch.long)

    def grad_of(loss_fn) -> torch.Tensor:
        xx = x.clone().requires_grad_(True)
        loss_fn(xx).backward()
        return xx.grad

    def manual(xx: torch.Tensor, detach: bool) -> torch.Tensor:
        top, left = model.context(xx[:, :1], ids, q), model.context(xx[:, 1:], ids + 1, q)
        d = (lambda t: t.detach()) if detach else (lambda t: t)
        return (
            relative_distance(top[:, n:], d(left[:, n:])) + relative_distance(left[:, :n], d(top[:, :n]))
        ).mean() / 2

    got = grad_of(lambda xx: model.cross_view_distance(xx, q, target="seen"))
    assert torch.allclose(got, grad_of(lambda xx: manual(xx, True)), atol=1e-7)
    assert not torch.allclose(got, grad_of(lambda xx: manual(xx, False)), atol=1e-7)


def write_random_episodes(folder: Path, episodes: int = 3, length: int = 10, size: int = 32) -> Path:
    """Real ACT-layout files of random frames and states: what the data module reads."""
    rng = np.random.default_rng(0)
    folder.mkdir(parents=True, exist_ok=True)
    for seed in range(episodes):
        qpos = rng.normal(size=(length, 3)).astype(np.float32)
        images = {c: rng.integers(0, 256, (length, size, size, 3), dtype=np.uint8) for c in CAMERAS}
        attrs = {"sim": True, "task": "random", "seed": seed, "success": True, "max_reward": 1.0}
        write_episode(episode_path(folder, seed), Episode(qpos, qpos.copy(), qpos.copy(), images, attrs))
    return folder


@pytest.mark.parametrize("weight", [0.0, 0.5])
def test_consistency_term_in_a_lightning_fit(tmp_path, weight):
    from maeselect.data import ChunkDataModule

    data = write_random_episodes(tmp_path / "data")
    dm = ChunkDataModule(
        str(data), cameras=CAMERAS, chunk_size=4, image_size=32, batch_size=4, num_workers=0,
        val_fraction=0.34, pairs=False,
    )  # fmt: skip
    torch.manual_seed(0)
    module = MAEPretrainModule(
        tiny(), cameras=CAMERAS, image_log_every_n_epochs=0, consistency_weight=weight, consistency_samples=2
    )
    trainer = pl.Trainer(
        max_epochs=1, limit_train_batches=3, limit_val_batches=1, accelerator="cpu",
        default_root_dir=tmp_path, enable_progress_bar=False, logger=False, enable_checkpointing=False,
    )  # fmt: skip
    trainer.fit(module, datamodule=dm)
    m = trainer.callback_metrics
    if weight == 0:  # the paper: no extra term, nothing logged for it
        assert "train/cross_view" not in m and "val/cross_view" not in m
    else:
        total = m["train/mae_loss_step"] + weight * m["train/cross_view_step"]
        assert torch.allclose(m["train/loss_step"], total, atol=1e-6)
        assert m["val/cross_view"] > 0
    ckpt = tmp_path / "mae.ckpt"
    trainer.save_checkpoint(ckpt)
    assert load_mvmae(ckpt).config["context_readout"] == "all"


def test_consistency_options_are_checked():
    with pytest.raises(ValueError, match="consistency_weight >= 0"):
        MAEPretrainModule(tiny(), consistency_weight=-1.0)
    with pytest.raises(ValueError, match="consistency_samples >= 1"):
        MAEPretrainModule(tiny(), consistency_samples=0)
    with pytest.raises(
        ValueError, match=r"consistency_target 'all' is not one of \('seen', 'both', 'seen_ratio'\)"
    ):
        MAEPretrainModule(tiny(), consistency_target="all")


def test_options_that_need_one_block_per_view_refuse_the_view_mean_readout():
    from maeselect.models.observation import build_observation

    mvmae = dict(
        patch_size=8, embed_dim=32, depth=1, num_heads=2, decoder_embed_dim=32, decoder_depth=1,
        decoder_num_heads=2, context_readout="view_mean",
    )  # fmt: skip
    with pytest.raises(ValueError, match="mark_visible needs the MV-MAE's context_readout: all"):
        build_observation("mae_context", CAMERAS, 32, 3, mvmae=mvmae, mark_visible=True)
    observation = build_observation("mae_context", CAMERAS, 32, 3, mvmae=mvmae)
    with pytest.raises(ValueError, match="memory_embedding needs the MV-MAE's context_readout: all"):
        observation.token_layout([0])
