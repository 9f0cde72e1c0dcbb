"""Algorithm 1's gradient facts: psi learns only from L_action(t+T), through the straight-through
estimator; theta and phi learn from every term of L_total."""

from __future__ import annotations

import pytest
import torch
from policy_parts import CAMERAS, make_batch, make_module


def _grads(module, loss: torch.Tensor) -> dict[str, torch.Tensor | None]:
    module.zero_grad(set_to_none=True)
    loss.backward(retain_graph=True)
    return {n: (p.grad.clone() if p.grad is not None else None) for n, p in module.named_parameters()}


def _selector_grad_norm(grads: dict) -> float:
    return sum(float(g.abs().sum()) for n, g in grads.items() if n.startswith("selector.") and g is not None)


@pytest.mark.parametrize("decoder", ["diffusion", "act"])
def test_selector_learns_only_from_next_chunk_loss(decoder):
    torch.manual_seed(0)
    module = make_module(decoder)
    module.set_stage(2)
    out = module.losses(make_batch())
    g_next = _grads(module, out["next_action"])
    g_now = _grads(module, out["action"])
    g_mae = _grads(module, out["mae"])
    assert _selector_grad_norm(g_next) > 0, "L_action(t+T) must reach the selector through the STE"
    assert _selector_grad_norm(g_now) == 0, "L_action(t) must not reach the selector"
    assert _selector_grad_norm(g_mae) == 0, "L_MAE must not reach the selector"
    # theta (decoder) and phi (MV-MAE) learn from both action terms; phi also from L_MAE.
    for grads in (g_now, g_next):
        assert any(g is not None and g.abs().sum() > 0 for n, g in grads.items() if n.startswith("decoder."))
        assert any(
            g is not None and g.abs().sum() > 0 for n, g in grads.items() if n.startswith("observation.")
        )
    assert any(g is not None and g.abs().sum() > 0 for n, g in g_mae.items() if n.startswith("observation."))


def test_total_is_eq5():
    torch.manual_seed(0)
    module = make_module(lambda1=2.0, lambda2=1.0)
    module.set_stage(2)
    out = module.losses(make_batch())
    expected = out["action"] + 2.0 * out["next_action"] + 1.0 * out["mae"]
    assert torch.allclose(out["total"], expected)


def test_stage_one_without_lambda1_trains_on_chunk_t_alone():
    """lambda1 = 0 in stage one (the one-chunk view-agnostic row of issue 18): chunk t+T has no
    weight, so it is not computed, and every view still gets L_action(t) and L_MAE."""
    torch.manual_seed(0)
    module = make_module(lambda1=0.0, lambda2=1.0)
    out = module.losses(make_batch())
    assert "next_action" not in out and "choice" not in out
    assert torch.allclose(out["total"], out["action"] + out["mae"])
    grads = _grads(module, out["total"])
    assert any(g is not None and g.abs().sum() > 0 for n, g in grads.items() if n.startswith("decoder."))
    # With lambda1 > 0 the same batch trains on chunk t+T too.
    torch.manual_seed(0)
    assert "next_action" in make_module(lambda1=2.0).losses(make_batch())


def test_stage_one_freezes_selector_and_draws_random_views():
    torch.manual_seed(0)
    module = make_module()
    assert int(module.stage) == 1
    assert not any(p.requires_grad for p in module.selector.parameters())
    choices = torch.cat([module.losses(make_batch(b=16, seed=i))["choice"] for i in range(4)])
    # Uniform draws over two views: both appear (P(all 64 the same) = 2^-63).
    assert set(choices.tolist()) == {0, 1}
    module.set_stage(2)
    assert all(p.requires_grad for p in module.selector.parameters())


def test_selected_view_is_the_argmax_view():
    """The second chunk is processed from exactly the image the selector chose (y . O_{t+T})."""
    torch.manual_seed(0)
    module = make_module()
    module.set_stage(2)
    batch = make_batch()
    seen = {}

    def spy(mod, args):
        seen.setdefault("calls", []).append(args[0].detach().clone())

    handle = module.observation.register_forward_pre_hook(spy)
    out = module.losses(batch)
    handle.remove()
    # calls: C_t, C_{t+T}, then the MV-MAE loss runs through mae(), not observation.forward.
    next_view = seen["calls"][1][:, 0]
    choice = out["choice"]
    expected = batch["next_images"][torch.arange(4), choice].float() / 255
    assert torch.equal(next_view, expected)


def test_fixed_view_baseline_sees_only_its_views():
    module = make_module(select=False, views=["left"], observation="resnet", lambda2=0.0)
    batch = make_batch(pairs=False)
    seen = []
    module.observation.register_forward_pre_hook(lambda m, a: seen.append((a[0].clone(), a[1].clone())))
    out = module.losses(batch)
    assert "next_action" not in out and "mae" not in out
    views, ids = seen[0]
    assert views.shape[1] == 1 and (ids == 1).all()
    assert torch.equal(views[:, 0], batch["images"][:, 1].float() / 255)


def test_fixed_view_baseline_given_chunk_pairs_trains_eq5_on_its_views():
    """data.pairs: true on a fixed-view row (issue 18's diagnosis): L_action(t+T) from the same
    camera at weight lambda1, the next chunk's own image and actions, and no selector."""
    module = make_module(select=False, views=["left"], observation="resnet", lambda1=2.0, lambda2=0.0)
    batch = make_batch()
    seen = []
    module.observation.register_forward_pre_hook(lambda m, a: seen.append(a[0].clone()))
    torch.manual_seed(0)
    out = module.losses(batch)
    assert torch.allclose(out["total"], out["action"] + 2.0 * out["next_action"])
    assert len(seen) == 2 and torch.equal(seen[1][:, 0], batch["next_images"][:, 1].float() / 255)
    # The next chunk's actions are what it learns: other actions there give another loss.
    torch.manual_seed(0)
    moved = module.losses(dict(batch, next_actions=-batch["next_actions"]))
    assert torch.equal(moved["action"], out["action"])
    assert not torch.allclose(moved["next_action"], out["next_action"])
    # lambda1 = 0 keeps the baseline on chunk t alone even when the data has pairs.
    zero = make_module(select=False, views=["left"], observation="resnet", lambda1=0.0, lambda2=0.0)
    assert "next_action" not in zero.losses(batch)


def test_bad_view_configuration_is_refused():
    with pytest.raises(ValueError, match="views"):
        make_module(select=False, views=["wrist"])
    with pytest.raises(ValueError, match="null with a selector"):
        make_module(select=True, views=["top"])


def _loss(module, batch: dict, seed: int = 0) -> torch.Tensor:
    torch.manual_seed(seed)  # the same diffusion steps, noise and dropout masks for both batches
    return module.losses(batch)["total"]


def test_state_dropout_hides_qpos_in_training_only():
    batch = make_batch(b=8, pairs=False)
    moved = dict(batch, qpos=-batch["qpos"])
    hidden = make_module(select=False, views=["top"], observation="resnet", state_dropout=1.0)
    hidden.train()
    assert torch.equal(_loss(hidden, batch), _loss(hidden, moved))  # qpos never reaches a network
    hidden.eval()  # validation and inference always see the state
    assert not torch.allclose(_loss(hidden, batch), _loss(hidden, moved))
    seen = make_module(select=False, views=["top"], observation="resnet", state_dropout=0.0).train()
    assert not torch.allclose(_loss(seen, batch), _loss(seen, moved))
    # A fraction hides the state of part of the batch: some samples' losses move, not all.
    half = make_module(select=False, views=["top"], observation="resnet", state_dropout=0.5).train()
    per_sample = []
    for b in (batch, moved):
        one = [{k: v[i : i + 1] for k, v in b.items()} for i in range(8)]
        per_sample.append(torch.stack([_loss(half, sample, i) for i, sample in enumerate(one)]))
    same = torch.isclose(per_sample[0], per_sample[1])
    assert 0 < int(same.sum()) < 8
    with pytest.raises(ValueError, match="state_dropout must be in"):
        make_module(select=False, views=["top"], state_dropout=1.5)


def test_decoder_per_view_trains_each_camera_on_its_own_samples():
    """decoder_per_view: the camera drawn for a sample picks the decoder that learns from it; a
    fixed-view baseline of several cameras cannot have one."""
    torch.manual_seed(0)
    module = make_module(decoder_per_view=True, lambda1=0.0)
    heads = module.decoder.heads
    assert len(heads) == len(CAMERAS)

    def trained(b: int) -> list[bool]:
        out = module.losses(make_batch(b=b))
        module.zero_grad(set_to_none=True)
        out["action"].backward()
        return [any(p.grad is not None and p.grad.abs().sum() > 0 for p in h.parameters()) for h in heads]

    assert sum(trained(1)) == 1  # one sample, one camera: only its decoder learns
    assert all(trained(8))  # (seeded) both cameras drawn: both learn
    with pytest.raises(ValueError, match="decoder_per_view needs one camera a sample"):
        make_module(select=False, views=list(CAMERAS), decoder_per_view=True)
    single = make_module(select=False, views=[CAMERAS[1]], decoder_per_view=True)
    single.losses(make_batch(pairs=False))["total"].backward()
    assert all(p.grad is None for p in single.decoder.heads[0].parameters())
    assert any(p.grad is not None for p in single.decoder.heads[1].parameters())


def _who_learns(module, parts: list[torch.nn.Module]) -> dict[tuple[str, int], list[bool]]:
    """For one-sample batches of 12 seeds: per (loss term, camera of the sample), which of ``parts``
    receive a gradient. Exactly the sample's camera's decoder must learn (and, on chunk t+T, the
    camera the module chose)."""
    seen: dict[tuple[str, int], list[bool]] = {}
    for seed in range(12):
        torch.manual_seed(seed)
        out = module.losses(make_batch(b=1, seed=seed))
        for term in ("action", "next_action"):
            module.zero_grad(set_to_none=True)
            out[term].backward(retain_graph=True)
            heads = [any(p.grad is not None for p in h.parameters()) for h in module.decoder.heads]
            assert sum(heads) == 1  # one sample: exactly its camera's decoder learns
            camera = heads.index(True)
            if term == "next_action":
                assert camera == int(out["choice"])
            seen[term, camera] = [
                any(p.grad is not None and p.grad.abs().sum() > 0 for p in m.parameters()) for m in parts
            ]
    return seen


def test_phi_views_keeps_other_cameras_action_loss_out_of_phi():
    """phi_views: a sample seen from a camera outside it trains its decoder but not the MV-MAE, on
    chunk t and on chunk t+T alike; inside it, both learn. Bad names and the pixel-space estimator
    in stage two are refused."""
    module = make_module(decoder_per_view=True, phi_views=[CAMERAS[1]], stage_two_at=1.0, lambda2=0.0)
    assert _who_learns(module, [module.observation]) == {
        ("action", 0): [False],
        ("action", 1): [True],
        ("next_action", 0): [False],
        ("next_action", 1): [True],
    }
    with pytest.raises(ValueError, match=r"phi_views \['front'\] must name some of data.cameras"):
        make_module(phi_views=["front"], stage_two_at=1.0)
    with pytest.raises(ValueError, match="phi_views cannot be combined with the pixel-space"):
        make_module(phi_views=[CAMERAS[1]])
    make_module(phi_views=[CAMERAS[1]], objective="counterfactual")  # no pixel path: allowed


def test_counterfactual_on_every_view_trains_every_cameras_decoder_and_phi():
    """Counterfactual with a decoder and a phi per camera: chunk t+T's loss trains every camera's
    decoder and MV-MAE copy under ``train_views: all``, and only the chosen camera's under
    ``chosen``."""

    def learns(parts) -> list[bool]:
        return [any(p.grad is not None and p.grad.abs().sum() > 0 for p in m.parameters()) for m in parts]

    for train_views in ("all", "chosen"):
        torch.manual_seed(0)
        module = make_module(
            decoder_per_view=True,
            phi_per_view=True,
            objective="counterfactual",
            objective_args={"train_views": train_views},
            lambda2=0.0,
        )
        module.set_stage(2)
        out = module.losses(make_batch(b=1))
        module.zero_grad(set_to_none=True)
        out["next_action"].backward()
        chosen = int(out["choice"])
        want = [True] * len(CAMERAS) if train_views == "all" else [v == chosen for v in range(len(CAMERAS))]
        assert learns(module.decoder.heads) == want
        assert learns(module.observation.copies) == want


def test_chunk_t_on_every_view_trains_every_cameras_copy_from_each_sample():
    """chunk_t_views: all: one sample's L_action(t) trains every camera's decoder and MV-MAE copy
    (``drawn``, the paper, trains only its drawn camera's); the selector still reads the drawn
    view's C_t; bad values and a fixed-view baseline are refused."""

    def learns(parts) -> list[bool]:
        return [any(p.grad is not None and p.grad.abs().sum() > 0 for p in m.parameters()) for m in parts]

    for chunk_t_views, many in (("all", True), ("drawn", False)):
        torch.manual_seed(0)
        module = make_module(
            decoder_per_view=True, phi_per_view=True, lambda1=0.0, lambda2=0.0, chunk_t_views=chunk_t_views
        )
        out = module.losses(make_batch(b=1))
        module.zero_grad(set_to_none=True)
        out["action"].backward()
        assert sum(learns(module.decoder.heads)) == (len(CAMERAS) if many else 1)
        assert sum(learns(module.observation.copies)) == (len(CAMERAS) if many else 1)
    # With the counterfactual objective in stage two the selector's input is the drawn view's C_t.
    torch.manual_seed(1)
    module = make_module(objective="counterfactual", chunk_t_views="all", lambda2=0.0)
    module.set_stage(2)
    seen = []
    module.selector.register_forward_hook(lambda m, args, out: seen.append(args[0]))
    torch.manual_seed(2)
    batch = make_batch(b=3)
    module.losses(batch)
    torch.manual_seed(2)
    v_t = torch.randint(len(CAMERAS), (3,))
    qpos = module.normalizer.normalize("qpos", batch["qpos"].float())
    drawn = module.observation(
        batch["images"][torch.arange(3), v_t].float().div(255).unsqueeze(1), v_t[:, None], qpos
    )
    torch.testing.assert_close(seen[0], drawn)
    with pytest.raises(ValueError, match="chunk_t_views must be one of drawn, all; got 'every'"):
        make_module(chunk_t_views="every")
    with pytest.raises(ValueError, match="chunk_t_views applies to a policy with a selector"):
        make_module(select=False, views=[CAMERAS[0]], chunk_t_views="all")


def test_phi_per_view_trains_each_cameras_own_mv_mae():
    """phi_per_view: every camera has its own copy of the MV-MAE, all starting from the same
    weights; a sample's action losses (chunk t and chunk t+T) train its camera's copy only, a mixed
    batch gives each sample its own copy's context, L_MAE trains every copy, and a frozen MV-MAE
    or a baseline that sees two cameras at once is refused."""
    torch.manual_seed(0)
    module = make_module(decoder_per_view=True, phi_per_view=True, stage_two_at=1.0, lambda2=1.0)
    copies = module.observation.copies
    assert len(copies) == len(CAMERAS)
    for a, b in zip(copies[0].state_dict().values(), copies[1].state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert _who_learns(module, list(copies)) == {
        ("action", 0): [True, False],
        ("action", 1): [False, True],
        ("next_action", 0): [True, False],
        ("next_action", 1): [False, True],
    }
    out = module.losses(make_batch(b=4))
    module.zero_grad(set_to_none=True)
    out["mae"].backward()
    assert all(any(p.grad is not None and p.grad.abs().sum() > 0 for p in c.parameters()) for c in copies)

    # Routing: once the copies differ, a mixed batch gets what each copy gives its own rows.
    with torch.no_grad():
        for p in copies[1].parameters():
            p.add_(0.05 * torch.randn_like(p))
    batch = make_batch(b=4)
    views = batch["images"][:, :1].float() / 255
    ids = torch.tensor([[0], [1], [1], [0]])
    qpos = batch["qpos"]
    mixed = module.observation(views, ids, qpos)
    for i in range(4):
        alone = copies[int(ids[i, 0])](views[i : i + 1], ids[i : i + 1], qpos[i : i + 1])
        torch.testing.assert_close(mixed[i : i + 1], alone)
    assert not torch.allclose(copies[0](views, ids, qpos), copies[1](views, ids, qpos))

    with pytest.raises(ValueError, match="phi_per_view with freeze_mae: true"):
        make_module(phi_per_view=True, freeze_mae=True, objective="counterfactual")
    with pytest.raises(ValueError, match="phi_per_view needs one camera a sample"):
        make_module(select=False, views=list(CAMERAS), phi_per_view=True)
    with pytest.raises(ValueError, match="phi_per_view is for observation: mae_context or resnet"):
        make_module(observation="mae_encoder", phi_per_view=True)


def test_dp_select_gives_each_camera_its_own_resnet_and_decoder():
    """DP-Select (``observation: resnet`` with a ResNet and a decoder per camera): a sample's action
    losses train its own camera's ResNet and decoder only, there is no L_MAE, and the selector
    still learns from the counterfactual comparison of the cameras."""
    torch.manual_seed(0)
    module = make_module(
        observation="resnet",
        decoder_per_view=True,
        phi_per_view=True,
        objective="counterfactual",
        lambda2=0.0,
        stage_two_at=1.0,
    )
    copies = module.observation.copies
    assert len(copies) == len(CAMERAS) and not hasattr(module.observation, "mae_ids")
    assert _who_learns(module, list(copies)) == {
        ("action", 0): [True, False],
        ("action", 1): [False, True],
        ("next_action", 0): [True, False],
        ("next_action", 1): [False, True],
    }
    module.set_stage(2)
    out = module.losses(make_batch(b=4))
    assert out.get("mae") is None
    module.zero_grad(set_to_none=True)
    out["selector_loss"].backward()
    assert _selector_grad_norm({n: p.grad for n, p in module.named_parameters() if p.grad is not None}) > 0
    assert module.spec()["observation"] == "resnet" and module.spec()["phi_per_view"]
