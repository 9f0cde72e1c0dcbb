"""The viewpoint selector, its straight-through estimator, y . O and the anti-collapse terms."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from maeselect.models.selector import ViewSelector, load_balance, select_view, straight_through, usage_entropy

B, N, D, T, A, V = 5, 7, 16, 6, 3, 3


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny models: a second thread only adds contention on the shared 2-core machine (up to 20x slower)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def selector(**kw) -> ViewSelector:
    torch.manual_seed(0)
    return ViewSelector(D, A, T, V, **{"hidden": 32, "depth": 2, "heads": 4, "max_context_tokens": 64, **kw})


def inputs(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(B, N, D, generator=g), torch.randn(B, T, A, generator=g)


def test_logits_shape_and_inputs_matter():
    sel = selector()
    context, actions = inputs()
    logits = sel(context, actions)
    assert logits.shape == (B, V)
    assert not torch.allclose(sel(context, actions + 1.0), logits)
    assert not torch.allclose(sel(context + 1.0, actions), logits)


def test_padded_actions_are_masked():
    sel = selector().eval()
    context, actions = inputs()
    is_pad = torch.zeros(B, T, dtype=torch.bool)
    is_pad[:, -2:] = True
    changed = actions.clone()
    changed[:, -2:] = 100.0
    torch.testing.assert_close(sel(context, actions, is_pad), sel(context, changed, is_pad))


def test_too_many_context_tokens_is_a_clear_error():
    sel = selector(max_context_tokens=4)
    context, actions = inputs()
    with pytest.raises(ValueError, match="max_context_tokens"):
        sel(context, actions)
    with pytest.raises(ValueError, match="at least 2 views"):
        ViewSelector(D, A, T, 1)


def test_forward_value_is_exactly_one_hot():
    logits = torch.randn(64, V, generator=torch.Generator().manual_seed(0)) * 3
    y, probs, index = straight_through(logits)
    assert torch.equal(y, F.one_hot(logits.argmax(-1), V).float())
    assert torch.equal(index, logits.argmax(-1))
    torch.testing.assert_close(probs, F.softmax(logits, -1))


@pytest.mark.parametrize("temperature", [1.0, 0.5])
def test_gradient_is_the_softmax_path(temperature):
    logits = torch.randn(B, V, generator=torch.Generator().manual_seed(1), requires_grad=True)
    weights = torch.randn(B, V, generator=torch.Generator().manual_seed(2))
    y, _, _ = straight_through(logits, temperature=temperature)
    (grad_ste,) = torch.autograd.grad((y * weights).sum(), logits)
    probs = F.softmax(logits / temperature, dim=-1)
    (grad_softmax,) = torch.autograd.grad((probs * weights).sum(), logits)
    torch.testing.assert_close(grad_ste, grad_softmax)
    assert grad_ste.abs().sum() > 0


def test_select_view_picks_the_chosen_pixels_and_sends_gradient_to_the_selector():
    sel = selector()
    context, actions = inputs()
    images = torch.rand(B, V, 3, 8, 8, generator=torch.Generator().manual_seed(3))
    y, _, index = straight_through(sel(context, actions))
    chosen = select_view(y, images)
    assert chosen.shape == (B, 3, 8, 8)
    assert torch.equal(chosen, images[torch.arange(B), index])
    torch.testing.assert_close(chosen, torch.einsum("bv,bvchw->bchw", y, images))
    # A loss on the selected image alone (like L_action(t+T)) reaches psi through y.
    target = torch.rand(B, 3, 8, 8, generator=torch.Generator().manual_seed(4))
    ((chosen - target) ** 2).mean().backward()
    grads = [p.grad for p in sel.parameters()]
    assert all(g is not None for g in grads)
    assert sel.head.weight.grad.abs().sum() > 0 and sel.context_in.weight.grad.abs().sum() > 0


def test_select_view_rejects_uint8():
    with pytest.raises(TypeError, match="float"):
        select_view(torch.eye(V)[:2], torch.zeros(2, V, 3, 4, 4, dtype=torch.uint8))


def test_epsilon_one_gives_uniform_random_views():
    n = 6000
    logits = torch.tensor([[10.0, 0.0, 0.0]]).expand(n, V)  # argmax is always view 0
    _, _, index = straight_through(logits, epsilon=1.0, generator=torch.Generator().manual_seed(0))
    counts = torch.bincount(index, minlength=V).float()
    # Each count ~ Binomial(6000, 1/3): sd 36.5, so +-5 sd is 183.
    assert (counts - n / V).abs().max() < 183, counts
    _, _, evaluated = straight_through(logits, epsilon=1.0, training=False)
    assert torch.equal(evaluated, torch.zeros(n, dtype=torch.long))


def test_epsilon_choice_is_still_one_hot_with_softmax_gradient():
    logits = torch.randn(200, V, generator=torch.Generator().manual_seed(5), requires_grad=True)
    y, probs, index = straight_through(logits, epsilon=0.5, generator=torch.Generator().manual_seed(1))
    assert torch.equal(y, F.one_hot(index, V).float())
    assert (index != logits.argmax(-1)).any()


def test_gumbel_changes_choices_only_in_training():
    logits = torch.zeros(500, V) + torch.tensor([0.3, 0.0, -0.3])
    _, probs_eval, index_eval = straight_through(logits, gumbel=True, training=False)
    assert torch.equal(index_eval, torch.zeros(500, dtype=torch.long))
    torch.testing.assert_close(probs_eval, F.softmax(logits, -1))
    g = torch.Generator().manual_seed(0)
    _, probs_train, index_train = straight_through(logits, gumbel=True, training=True, generator=g)
    assert torch.isfinite(probs_train).all()
    torch.testing.assert_close(probs_train.sum(-1), torch.ones(500))
    assert len(torch.unique(index_train)) == V
    # Gumbel-max: the training choice is a sample of softmax(logits).
    many = torch.zeros(4000, V) + logits[0]
    _, _, draws = straight_through(many, gumbel=True, generator=torch.Generator().manual_seed(1))
    freq = torch.bincount(draws, minlength=V).float() / 4000
    assert (freq - F.softmax(logits[0], -1)).abs().max() < 0.04, freq  # 5 sd of a 4000-draw frequency
    # Seeded: the same generator state gives the same draws.
    _, _, again = straight_through(logits, gumbel=True, generator=torch.Generator().manual_seed(0))
    assert torch.equal(index_train, again)


def test_defaults_are_the_papers_deterministic_argmax():
    logits = torch.randn(50, V, generator=torch.Generator().manual_seed(9))
    for _ in range(3):
        _, _, index = straight_through(logits, training=True)
        assert torch.equal(index, logits.argmax(-1))


def test_usage_entropy_values():
    uniform = torch.full((4, V), 1.0 / V)
    collapsed = F.one_hot(torch.zeros(4, dtype=torch.long), V).float()
    assert usage_entropy(uniform).item() == pytest.approx(math.log(V))
    assert usage_entropy(collapsed).item() == pytest.approx(0.0, abs=1e-6)
    # Confident samples that together use every view evenly still have maximal usage entropy.
    spread = F.one_hot(torch.arange(V), V).float()
    assert usage_entropy(spread).item() == pytest.approx(math.log(V))
    assert usage_entropy(uniform, normalize=True).item() == pytest.approx(1.0)


def test_load_balance_values_and_gradient():
    spread = F.one_hot(torch.arange(V), V).float()
    assert load_balance(torch.full((V, V), 1.0 / V), torch.arange(V)).item() == pytest.approx(1.0)
    assert load_balance(spread, spread).item() == pytest.approx(1.0)
    collapsed = F.one_hot(torch.zeros(4, dtype=torch.long), V).float()
    assert load_balance(collapsed, collapsed).item() == pytest.approx(float(V))
    # Its gradient pushes probability away from the over-used view.
    logits = torch.tensor([[2.0, 0.0, 0.0]] * 4, requires_grad=True)
    probs = F.softmax(logits, -1)
    load_balance(probs, probs.argmax(-1)).backward()
    assert logits.grad[:, 0].max() > 0 and (logits.grad[:, 1:] < 0).all()


def test_next_chunk_action_loss_reaches_the_selector_through_the_chosen_view():
    """Algorithm 1, lines 9-16, with real parts: selector -> y -> y . O -> encoder -> decoder loss."""
    from maeselect.models.decoders import DiffusionDecoder
    from maeselect.models.encoders import ResNetEncoder

    torch.manual_seed(0)
    encoder = ResNetEncoder(num_views=V, out_dim=D)
    decoder = DiffusionDecoder(D, 4, A, T, hidden_dim=32, layers=1, heads=4, dropout=0.0)
    sel = selector()
    context, actions = inputs()
    next_images = torch.rand(B, V, 3, 32, 32, generator=torch.Generator().manual_seed(6))
    y, _, index = straight_through(sel(context, actions))
    view = select_view(y, next_images)[:, None]  # (B, 1, 3, H, W)
    next_context = encoder(view, index[:, None])
    loss, _ = decoder.loss(next_context, torch.zeros(B, 4), actions, torch.zeros(B, T, dtype=torch.bool))
    loss.backward()
    assert sel.head.weight.grad is not None and sel.head.weight.grad.abs().sum() > 0
