"""MV-MAE unit tests: dual masking, sin-cos embeddings, gradient paths, shapes, context() and errors."""

from __future__ import annotations

import math

import pytest
import torch

from maeselect.models.mvmae import MVMAE
from maeselect.models.pos_embed import sincos_2d


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny(num_views: int = 2, image_size: int = 32, patch_size: int = 8, **kwargs) -> MVMAE:
    args = dict(
        embed_dim=32,
        depth=1,
        num_heads=2,
        decoder_embed_dim=32,
        decoder_depth=1,
        decoder_num_heads=2,
        state_dim=3,
        mask_ratio=0.75,
    )
    args.update(kwargs)
    return MVMAE(num_views, image_size=image_size, patch_size=patch_size, **args)


def batch(model: MVMAE, b: int = 4, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    s = model.image_size
    return torch.rand(b, model.num_views, 3, s, s, generator=g), torch.randn(b, model.state_dim, generator=g)


# -- masking ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "num_views, image_size, patch_size, ratio, masked_views, keep",
    [
        (2, 224, 16, 0.9, 1, 19),  # the paper's setting: floor(196 * 0.1) patches of one view
        (2, 64, 8, 0.9, 1, 6),
        (3, 32, 8, 0.75, 1, 4),
        (1, 32, 8, 0.5, 1, 8),  # V = 1: no view masking
        (2, 16, 8, 0.9, 0, 1),  # at least one patch per view
    ],
)
def test_masking_keeps_exactly_the_expected_tokens(
    num_views, image_size, patch_size, ratio, masked_views, keep
):
    model = tiny(num_views, image_size, patch_size, mask_ratio=ratio, masked_views=masked_views)
    n_p = (image_size // patch_size) ** 2
    assert model.num_patches == n_p and model.keep_per_view == keep
    visible_views, kept = model.sample_mask(64, torch.device("cpu"), torch.Generator().manual_seed(0))
    views_left = num_views - min(masked_views, num_views - 1)
    assert visible_views.shape == (64, views_left) and kept.shape == (64, views_left, keep)
    # Kept patch indices are distinct within a view and differ between samples (per-sample permutation).
    assert all(len(set(row.tolist())) == keep for row in kept.flatten(0, 1))
    if keep < n_p:
        assert len({tuple(k.tolist()) for k in kept[:, 0]}) > 1
    if image_size <= 64:  # run the full model on the small grids
        images, qpos = batch(model, 8)
        out = model(images, qpos)
        assert out.mask.shape == (8, num_views, n_p)
        assert ((~out.mask).sum(dim=(1, 2)) == views_left * keep).all()


def test_view_masking_removes_whole_views_never_all():
    model = tiny(3, mask_ratio=0.5, masked_views=2)
    images, qpos = batch(model, 64)
    out = model(images, qpos, generator=torch.Generator().manual_seed(0))
    assert (out.view_mask.sum(dim=1) == 2).all()
    # A removed view has every patch removed; a kept view keeps exactly keep_per_view patches.
    assert out.mask[out.view_mask].all()
    assert ((~out.mask[~out.view_mask]).sum(dim=-1) == model.keep_per_view).all()
    assert out.view_mask.any(dim=0).all()  # every view is removed in some sample: chosen at random

    clamped = tiny(3, masked_views=5)  # more than V - 1 is clamped: never all views
    assert clamped.masked_views == 2
    assert (clamped(*batch(clamped)).view_mask.sum(dim=1) == 2).all()
    single = tiny(1, masked_views=1)
    assert single.masked_views == 0 and not single(*batch(single)).view_mask.any()


# -- embeddings ---------------------------------------------------------------------------------------
def test_sincos_matches_its_closed_form():
    dim, h, w = 16, 3, 5
    pe = sincos_2d(dim, h, w)
    assert pe.shape == (h * w, dim)
    q = dim // 4
    for i in range(h):
        for j in range(w):
            for k in range(q):
                omega = 10000.0 ** (-k / q)
                row = pe[i * w + j]
                assert row[k] == pytest.approx(math.sin(i * omega), abs=1e-6)
                assert row[q + k] == pytest.approx(math.cos(i * omega), abs=1e-6)
                assert row[2 * q + k] == pytest.approx(math.sin(j * omega), abs=1e-6)
                assert row[3 * q + k] == pytest.approx(math.cos(j * omega), abs=1e-6)
    with pytest.raises(ValueError, match="divisible by 4"):
        sincos_2d(18, 3)


def test_position_embedding_is_fixed_and_view_embedding_learned():
    model = tiny()
    names = {n for n, _ in model.named_parameters()}
    assert "view_embed" in names and "decoder_view_embed" in names
    assert "pos_embed" not in names and "pos_embed" not in model.state_dict()  # recomputed, never trained
    assert torch.equal(model.pos_embed, sincos_2d(32, 4))


# -- gradients ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("target", ["pixels", "features"])
def test_masked_views_get_no_gradient_through_the_encoder(target):
    model = tiny(3, target=target, masked_views=1)
    images, qpos = batch(model, 6)
    images.requires_grad_(True)
    out = model(images, qpos)
    out.loss.backward()
    grad = images.grad.abs().sum(dim=(2, 3, 4))  # (B, V)
    assert (grad[out.view_mask] == 0).all()
    assert (grad[~out.view_mask] > 0).all()


def test_context_is_differentiable_through_a_straight_through_choice():
    model = tiny(2)
    images, qpos = batch(model, 3)
    logits = torch.randn(3, 2, requires_grad=True)
    probs = logits.softmax(dim=-1)
    y = probs + (torch.nn.functional.one_hot(probs.argmax(-1), 2).float() - probs).detach()
    view = torch.einsum("bv,bvchw->bchw", y, images)  # y . O_{t+T}
    context = model.context(view[:, None], probs.argmax(-1)[:, None], qpos)
    assert context.shape == (3, 2 * model.num_patches, model.context_dim)
    (context**2).mean().backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0


# -- shapes and API -----------------------------------------------------------------------------------
@pytest.mark.parametrize("num_views", [1, 2, 3])
@pytest.mark.parametrize("stem", ["conv", "resnet"])
def test_shapes_for_any_number_of_views(num_views, stem):
    model = tiny(num_views, image_size=48, patch_size=16, stem=stem)
    images, qpos = batch(model, 2)
    out = model(images, qpos)
    n_p = 9
    assert out.pred.shape == out.target.shape == (2, num_views, n_p, 3 * 16 * 16)
    assert out.mask.shape == (2, num_views, n_p) and out.loss.ndim == 0
    ids = torch.tensor([[num_views - 1], [0]])
    assert model.context(images[:, :1], ids, qpos).shape == (2, num_views * n_p, model.context_dim)
    assert model.encode(images[:, :1], ids).shape == (2, n_p, model.encoder_dim)
    if num_views > 1:
        all_ids = torch.arange(num_views).expand(2, -1)
        assert model.context(images, all_ids, qpos).shape == (2, num_views * n_p, 32)
        assert model.encode(images, all_ids).shape == (2, num_views * n_p, 32)


def test_any_patch_size_with_the_conv_stem():
    model = tiny(2, image_size=36, patch_size=12)  # 12 = 2 * 2 * 3: two stride-2 layers and one of stride 3
    out = model(*batch(model, 2))
    assert model.num_patches == 9 and out.pred.shape == (2, 2, 9, 3 * 144)


def test_context_places_the_given_view_and_matches_unmasked_reconstruction():
    # With nothing masked, forward() sees every token, in a shuffled order the transformer cannot tell
    # apart: its prediction must equal the prediction head applied to context() of all views.
    model = tiny(2, mask_ratio=0.0, masked_views=0, loss_on="all").eval()
    images, qpos = batch(model, 2)
    with torch.no_grad():
        out = model(images, qpos, generator=torch.Generator().manual_seed(3))
        context = model.context(images, torch.arange(2).expand(2, -1), qpos)
        assert torch.allclose(model.decoder_pred(context).view_as(out.pred), out.pred, atol=1e-5)
        # The view id matters: the same image declared as another view gives another context.
        as_0 = model.context(images[:, :1], torch.zeros(2, 1, dtype=torch.long), qpos)
        as_1 = model.context(images[:, :1], torch.ones(2, 1, dtype=torch.long), qpos)
        assert not torch.allclose(as_0, as_1)
        # And so does the joint state s_t (the decoder's state token).
        assert not torch.allclose(
            as_0, model.context(images[:, :1], torch.zeros(2, 1, dtype=torch.long), -qpos)
        )


def test_patchify_follows_the_feature_grid_and_round_trips():
    model = tiny(2, image_size=16, patch_size=8)
    images, _ = batch(model, 2)
    patches = model.patchify(images)
    i, j = 1, 0  # patch 2 of the row-major 2x2 grid
    expected = images[:, :, :, 8:16, 0:8].permute(0, 1, 3, 4, 2).reshape(2, 2, -1)
    assert torch.equal(patches[:, :, i * 2 + j], expected)
    assert torch.equal(model.unpatchify(patches), images)


def test_targets_and_losses():
    images, qpos = batch(tiny(), 3)
    norm = tiny(target="pixels_norm")
    t = norm(images, qpos).target
    assert torch.allclose(t.mean(-1), torch.zeros(()), atol=1e-4) and torch.allclose(
        t.std(-1), torch.ones(()), atol=1e-2
    )
    feats = tiny(target="features")
    assert feats(images, qpos).pred.shape[-1] == feats.stem.out_dim == feats.patch_dim
    assert feats.reconstruct_images(feats(images, qpos).pred, images) is None
    for loss_on in ("masked", "all"):
        model = tiny(loss_on=loss_on)
        out = model(images, qpos)
        per_patch = (out.pred - out.target).pow(2).mean(-1)
        expected = per_patch[out.mask].mean() if loss_on == "masked" else per_patch.mean()
        assert out.loss.item() == pytest.approx(expected.item(), rel=1e-5)
        assert not out.target.requires_grad
        assert model.reconstruct_images(out.pred, images).shape == images.shape


# -- errors -------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(image_size=30, patch_size=8), "multiple of"),
        (dict(stem="vit"), "stem 'vit' is not one of"),
        (dict(target="depth"), "target 'depth'"),
        (dict(loss_on="some"), "loss_on 'some'"),
        (dict(mask_ratio=1.0), r"mask_ratio must be in \[0, 1\)"),
        (dict(embed_dim=30), "divisible by 4"),
        (dict(stem="resnet", patch_size=12, image_size=36), "ResNet stage stride"),
        (dict(num_views=1, mask_ratio=0.0, loss_on="masked"), "nothing masked"),
    ],
)
def test_bad_configuration_is_refused(kwargs, match):
    args = dict(num_views=2)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        tiny(**args)


def test_bad_inputs_are_refused():
    model = tiny(2)
    images, qpos = batch(model, 2)
    with pytest.raises(ValueError, match="3 views; the model has 2"):
        model(torch.rand(2, 3, 3, 32, 32), qpos)
    with pytest.raises(ValueError, match=r"\(B, n, 3, 32, 32\)"):
        model(torch.rand(2, 2, 3, 24, 24), qpos)
    with pytest.raises(TypeError, match="uint8"):
        model((images * 255).to(torch.uint8), qpos)
    with pytest.raises(ValueError, match="qpos must be"):
        model(images, qpos[:, :2])
    with pytest.raises(ValueError, match=r"view_ids must lie in \[0, 2\)"):
        model.context(images[:, :1], torch.full((2, 1), 2), qpos)
    with pytest.raises(ValueError, match="repeat a view"):
        model.context(images, torch.zeros(2, 2, dtype=torch.long), qpos)
