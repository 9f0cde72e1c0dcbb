"""Action decoders: the interface, overfitting one batch, sampling, padding, and ACT's specifics."""

from __future__ import annotations

import pytest
import torch

from maeselect.models.decoders import DECODERS, ACTDecoder, ActionDecoder, DiffusionDecoder
from maeselect.models.decoders.diffusion import fill_padding

B, D, S, A, T = 6, 16, 3, 2, 8

TINY = {
    "diffusion": dict(hidden_dim=32, layers=2, heads=4, dropout=0.0),
    "act": dict(hidden_dim=32, heads=4, encoder_layers=1, memory_layers=1, layers=2, ffn_dim=64,
                dropout=0.0, latent_dim=4),
}
# (learning rate, steps) that overfit a single batch on this machine's 2 cores in a few seconds.
OVERFIT = {"diffusion": (1e-3, 60), "act": (1e-3, 80)}


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny models: a second thread only adds contention on the shared 2-core machine (up to 20x slower)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def make(name: str, **overrides) -> ActionDecoder:
    torch.manual_seed(0)
    return DECODERS[name](D, S, A, T, **{**TINY[name], **overrides})


def batch(n_tokens: int = 5, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    context = torch.randn(B, n_tokens, D, generator=g)
    qpos = torch.randn(B, S, generator=g)
    actions = torch.rand(B, T, A, generator=g) * 2 - 1
    is_pad = torch.zeros(B, T, dtype=torch.bool)
    is_pad[:2, -3:] = True  # two samples ran past their episode's end
    return context, qpos, actions, is_pad


def fixed_loss(model: ActionDecoder, *args, part: str | None = None) -> float:
    """The loss (or one logged part of it) on fixed noise, timesteps and latent samples."""
    with torch.no_grad():
        loss, logs = model.loss(*args, generator=torch.Generator().manual_seed(123))
    return (loss if part is None else logs[part]).item()


def train(model: ActionDecoder, args, lr: float, steps: int):
    """``steps`` AdamW steps on the one batch ``args``; returns the last loss and its logged parts."""
    optimiser = torch.optim.AdamW(model.parameters(), lr=lr)
    for _ in range(steps):
        loss, logs = model.loss(*args)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    return loss, logs


def test_registry():
    assert DECODERS == {"diffusion": DiffusionDecoder, "act": ACTDecoder}
    assert all(issubclass(cls, ActionDecoder) for cls in DECODERS.values())


@pytest.mark.parametrize("name", sorted(DECODERS))
def test_overfits_one_batch(name):
    model = make(name)
    args = batch()
    # The fixed generator measures both ends on the same noise, timesteps and latent samples.
    before = fixed_loss(model, *args)
    # For ACT the KL term alone could halve the total: require the imitation part to fall too.
    before_l1 = fixed_loss(model, *args, part="l1") if name == "act" else None
    loss, logs = train(model, args, *OVERFIT[name])
    after = fixed_loss(model, *args)
    assert torch.isfinite(loss) and all(torch.isfinite(v) for v in logs.values())
    assert after < 0.5 * before, (name, before, after)
    if before_l1 is not None:
        assert fixed_loss(model, *args, part="l1") < 0.5 * before_l1


@pytest.mark.parametrize("name", sorted(DECODERS))
@pytest.mark.parametrize("n_tokens", [1, 2, 50])
def test_sample_shape_finite_deterministic(name, n_tokens):
    model = make(name).eval()
    context, qpos, _, _ = batch(n_tokens)
    first = model.sample(context, qpos, generator=torch.Generator().manual_seed(7))
    again = model.sample(context, qpos, generator=torch.Generator().manual_seed(7))
    assert first.shape == (B, T, A)
    assert torch.isfinite(first).all()
    assert torch.equal(first, again)
    if name == "diffusion":
        other = model.sample(context, qpos, generator=torch.Generator().manual_seed(8))
        assert not torch.allclose(first, other)
        assert first.abs().max() <= 1.0  # clip_sample keeps chunks in the normalised range


@pytest.mark.parametrize("name", sorted(DECODERS))
def test_padded_steps_do_not_affect_loss(name):
    model = make(name).train()
    context, qpos, actions, is_pad = batch()
    changed = actions.clone()
    changed[is_pad] = torch.randn(int(is_pad.sum()), A) * 5
    assert fixed_loss(model, context, qpos, actions, is_pad) == pytest.approx(
        fixed_loss(model, context, qpos, changed, is_pad), rel=1e-6
    )
    # ...while a change at a valid step does change it (the comparison can fail).
    valid_change = actions.clone()
    valid_change[0, 0] += 1.0
    assert fixed_loss(model, context, qpos, valid_change, is_pad) != pytest.approx(
        fixed_loss(model, context, qpos, actions, is_pad), rel=1e-4
    )


@pytest.mark.parametrize("name", sorted(DECODERS))
def test_gradients_reach_context(name):
    model = make(name)
    context, qpos, actions, is_pad = batch()
    context.requires_grad_(True)
    loss, _ = model.loss(context, qpos, actions, is_pad)
    loss.backward()
    assert context.grad is not None and context.grad.abs().sum() > 0


@pytest.mark.parametrize("name", sorted(DECODERS))
def test_bad_shapes_are_named(name):
    model = make(name)
    context, qpos, actions, is_pad = batch()
    with pytest.raises(ValueError, match="context"):
        model.loss(context[..., :-1], qpos, actions, is_pad)
    with pytest.raises(ValueError, match="actions"):
        model.loss(context, qpos, actions[:, :-1], is_pad)
    with pytest.raises(ValueError, match="is_pad"):
        model.loss(context, qpos, actions, is_pad.float())
    with pytest.raises(TypeError, match="not_an_option"):
        DECODERS[name](D, S, A, T, not_an_option=1)


def test_fill_padding_repeats_last_valid_action():
    actions = torch.arange(2 * 5 * 1, dtype=torch.float32).reshape(2, 5, 1)
    is_pad = torch.tensor([[False, False, False, True, True], [False] * 5])
    filled = fill_padding(actions, is_pad)
    assert filled[0, :, 0].tolist() == [0, 1, 2, 2, 2]
    assert torch.equal(filled[1], actions[1])


def test_diffusion_schedulers_match_the_paper_setting():
    model = DiffusionDecoder(D, S, A, T, **TINY["diffusion"])
    for sched in (model.train_scheduler, model.sample_scheduler):
        assert sched.config.num_train_timesteps == 100
        assert sched.config.beta_schedule == "squaredcos_cap_v2"
        assert sched.config.prediction_type == "epsilon"
        assert sched.config.clip_sample
    assert model.num_inference_steps == 10
    context, qpos, _, _ = batch()
    g = torch.Generator().manual_seed(0)
    few = model.sample(context, qpos, generator=g, num_inference_steps=2)
    assert few.shape == (B, T, A)
    with pytest.raises(ValueError, match="num_inference_steps"):
        DiffusionDecoder(D, S, A, T, num_inference_steps=0, **TINY["diffusion"])


@pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
def test_diffusion_samples_approach_the_trained_chunks(prediction_type):
    """Both targets are read back correctly by DDIM: training on one batch brings samples to it.

    Reading a sample-trained output as noise (or the reverse) sends DDIM elsewhere, and this fails.
    """
    torch.manual_seed(0)
    model = DiffusionDecoder(D, S, A, T, prediction_type=prediction_type, **TINY["diffusion"])
    assert model.train_scheduler.config.prediction_type == prediction_type
    assert model.sample_scheduler.config.prediction_type == prediction_type
    context, qpos, actions, _ = batch()
    is_pad = torch.zeros(B, T, dtype=torch.bool)

    def sample_error() -> float:
        model.eval()
        chunks = model.sample(context, qpos, generator=torch.Generator().manual_seed(5))
        model.train()
        return (chunks - actions).abs().mean().item()

    before = sample_error()
    # epsilon needs ~700 steps here (mean error 0.64 -> 0.15); sample is at 0.04 by 300.
    train(model, (context, qpos, actions, is_pad), lr=2e-3, steps=700)
    after = sample_error()
    assert after < 0.5 * before, (prediction_type, before, after)


def test_diffusion_rejects_an_unknown_prediction_type():
    with pytest.raises(ValueError, match="prediction_type.*epsilon, sample.*'v_prediction'"):
        DiffusionDecoder(D, S, A, T, prediction_type="v_prediction", **TINY["diffusion"])


def test_act_kl_term_in_training():
    model = make("act").train()
    loss, logs = model.loss(*batch(), generator=torch.Generator().manual_seed(0))
    assert set(logs) == {"l1", "kl"}
    assert logs["kl"] > 0
    assert loss.item() == pytest.approx((logs["l1"] + model.kl_weight * logs["kl"]).item(), rel=1e-5)
    assert model.kl_weight == 10.0


def test_act_latent_is_zero_at_inference():
    model = make("act").eval()
    context, qpos, _, _ = batch()
    seen = []
    handle = model.latent_in.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].clone()))
    first = model.sample(context, qpos)
    handle.remove()
    assert len(seen) == 1 and torch.equal(seen[0], torch.zeros(B, model.latent_dim))
    # The style encoder is not consulted at inference: changing it leaves the chunk unchanged.
    with torch.no_grad():
        for p in model.style_encoder.parameters():
            p.add_(1.0)
    assert torch.equal(model.sample(context, qpos), first)


@pytest.mark.parametrize("layer", [0, -1])
def test_act_uses_every_decoder_layer(layer):
    model = make("act", layers=3).eval()
    context, qpos, _, _ = batch()
    before = model.sample(context, qpos)
    with torch.no_grad():
        for p in model.decoder.layers[layer].parameters():
            p.add_(0.1 * torch.randn_like(p))
    assert not torch.allclose(model.sample(context, qpos), before, atol=1e-4)


def test_act_every_decoder_layer_gets_gradient():
    model = make("act", layers=3)
    loss, _ = model.loss(*batch())
    loss.backward()
    for i, layer in enumerate(model.decoder.layers):
        grads = [p.grad for p in layer.parameters()]
        assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0, f"layer {i}"


def test_act_defaults_are_acts():
    model = ACTDecoder(D, S, A, T)
    assert model.latent_dim == 32 and model.kl_weight == 10.0
    assert len(model.style_encoder.layers) == 4 and len(model.memory_encoder.layers) == 4
    assert len(model.decoder.layers) == 7
    layer = model.decoder.layers[0]
    assert layer.linear1.out_features == 3200 and layer.self_attn.embed_dim == 512
    assert layer.self_attn.num_heads == 8


@pytest.mark.parametrize("name", sorted(DECODERS))
def test_per_view_decoder_routes_each_sample_to_its_cameras_head(name):
    """Sample i is decoded by heads[view[i]]: its loss and chunk are that head's, its gradient reaches
    that head only, and a one-camera batch is exactly the head's own draw (common random numbers)."""
    from maeselect.models.decoders.per_view import PerViewDecoder

    heads = [make(name), make(name)]
    torch.manual_seed(1)
    for p in heads[1].parameters():  # distinct heads, so routing to the wrong one shows
        p.data.add_(0.1 * torch.randn_like(p))
    dec = PerViewDecoder(heads)
    context, qpos, actions, is_pad = batch()
    view = torch.tensor([0, 1, 1, 0, 1, 0])
    per_sample, _ = dec.loss(context, qpos, actions, is_pad, reduction="none", view=view,
                             generator=torch.Generator().manual_seed(3))
    for v in (0, 1):
        rows = (view == v).nonzero(as_tuple=True)[0]
        g = torch.Generator().manual_seed(3)
        if v == 1:  # head 1 draws after head 0 has drawn for its samples
            heads[0].loss(context[view == 0], qpos[view == 0], actions[view == 0], is_pad[view == 0],
                          generator=g, reduction="none")
        own, _ = heads[v].loss(context[rows], qpos[rows], actions[rows], is_pad[rows], generator=g,
                               reduction="none")
        assert torch.allclose(per_sample[rows], own)
    # The batch mean is the mean over every non-padded step, as one decoder's is (ACT's KL term is
    # weighted by the same step counts, so only the diffusion loss is that mean exactly).
    mean, _ = dec.loss(context, qpos, actions, is_pad, view=view, generator=torch.Generator().manual_seed(3))
    steps = (~is_pad).sum(-1).float()
    if name == "diffusion":
        assert torch.allclose(mean, (per_sample * steps).sum() / steps.sum(), atol=1e-6)
        # A camera whose samples are all padding adds no steps, so it does not dilute the mean.
        padded = is_pad.clone()
        padded[view == 1] = True
        g = torch.Generator().manual_seed(3)
        mean_p, _ = dec.loss(context, qpos, actions, padded, view=view, generator=g)
        own0, _ = heads[0].loss(context[view == 0], qpos[view == 0], actions[view == 0], padded[view == 0],
                                generator=torch.Generator().manual_seed(3))
        assert torch.allclose(mean_p, own0, atol=1e-6)
    # One camera: exactly that head, same random numbers.
    only, _ = dec.loss(context, qpos, actions, is_pad, reduction="none", view=torch.ones(B, dtype=torch.long),
                       generator=torch.Generator().manual_seed(4))
    ref, _ = heads[1].loss(context, qpos, actions, is_pad, reduction="none",
                           generator=torch.Generator().manual_seed(4))
    assert torch.equal(only, ref)
    # Gradient of camera-0 samples reaches head 0 only.
    dec.zero_grad(set_to_none=True)
    zero = torch.zeros(B, dtype=torch.long)
    dec.loss(context, qpos, actions, is_pad, view=zero)[0].backward()
    assert all(p.grad is None for p in heads[1].parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in heads[0].parameters())
    # Chunks: each sample's from its head.
    dec.eval()
    chunks = dec.sample(context, qpos, generator=torch.Generator().manual_seed(7), view=view)
    for v in (0, 1):
        rows = view == v
        if name == "act":  # deterministic: the head alone gives the same chunk
            assert torch.allclose(chunks[rows], heads[v].sample(context[rows], qpos[rows]), atol=1e-6)
    assert chunks.shape == (B, T, A) and torch.isfinite(chunks).all()
    first = view == 0
    assert not torch.allclose(chunks[first][:1], heads[1].sample(context[first][:1], qpos[first][:1]))


def test_per_view_decoder_refuses_a_missing_or_unknown_camera():
    from maeselect.models.decoders.per_view import PerViewDecoder

    dec = PerViewDecoder([make("act"), make("act")])
    context, qpos, actions, is_pad = batch()
    with pytest.raises(ValueError, match="needs the camera of every sample"):
        dec.loss(context, qpos, actions, is_pad)
    with pytest.raises(ValueError, match=r"view indices must be in \[0, 2\)"):
        dec.sample(context, qpos, view=torch.full((B,), 2))
    with pytest.raises(ValueError, match="head 1 has sizes"):
        PerViewDecoder([make("act"), DECODERS["act"](D, S, A, T + 1, **TINY["act"])])
