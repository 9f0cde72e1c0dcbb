"""Selector objectives and the frozen-MV-MAE path: what each loss term reaches, common random numbers,
the context cache, and the camera order a checkpoint keeps."""

from __future__ import annotations

import pytest
import torch
from policy_parts import CAMERAS, DECODERS, TINY_MAE, A, H, S, T, make_batch, make_module

from maeselect.models.objectives import Counterfactual


def _grads(module, loss: torch.Tensor) -> dict[str, float]:
    """Summed |grad| per top-level part (observation, decoder, selector) of ``loss``."""
    module.zero_grad(set_to_none=True)
    loss.backward(retain_graph=True)
    out: dict[str, float] = {}
    for name, p in module.named_parameters():
        part = name.split(".")[0]
        out[part] = out.get(part, 0.0) + (float(p.grad.abs().sum()) if p.grad is not None else 0.0)
    return out


@pytest.mark.parametrize(
    "term, option", [("load_balance", "balance_weight"), ("usage_entropy", "entropy_weight")]
)
def test_anti_collapse_terms_reach_only_the_selector(term, option):
    torch.manual_seed(0)
    module = make_module(**{option: 0.1})
    module.set_stage(2)
    out = module.losses(make_batch())
    g = _grads(module, out[term])
    assert g["selector"] > 0
    assert g["observation"] == 0 and g["decoder"] == 0, f"{term} must not reach phi or theta: {g}"
    # The straight-through term still reaches phi through the selector's input (the chain rule of L_total).
    g_next = _grads(module, out["next_action"])
    assert g_next["selector"] > 0 and g_next["observation"] > 0


def test_counterfactual_trains_psi_by_its_cross_entropy_only():
    torch.manual_seed(0)
    module = make_module(objective="counterfactual")
    module.set_stage(2)
    out = module.losses(make_batch(b=8))
    g_sel = _grads(module, out["selector_loss"])
    assert g_sel["selector"] > 0 and g_sel["observation"] == 0 and g_sel["decoder"] == 0
    g_next = _grads(module, out["next_action"])
    assert g_next["selector"] == 0 and g_next["decoder"] > 0 and g_next["observation"] > 0
    expected = out["action"] + 2.0 * out["next_action"] + out["selector_loss"] + out["mae"]
    assert torch.allclose(out["total"], expected)


@pytest.mark.parametrize("decoder", ["diffusion", "act"])
def test_camera_losses_use_common_random_numbers(decoder):
    torch.manual_seed(0)
    dec = DECODERS[decoder](context_dim=16, state_dim=S, action_dim=A, chunk_size=T)
    ctx = torch.randn(6, 5, 16)
    qpos, actions = torch.rand(6, S), torch.rand(6, T, A) * 2 - 1
    is_pad = torch.zeros(6, T, dtype=torch.bool)
    is_pad[0, 3:] = True
    from maeselect.models.objectives.base import NextChunk

    nxt = NextChunk(qpos, actions, is_pad, None, None, None, None)
    # The same context under two "cameras": with the same noise and step, exactly the same loss.
    same = Counterfactual().camera_losses(dec, torch.stack([ctx, ctx], dim=1), nxt)
    assert torch.equal(same[:, 0], same[:, 1])
    other = Counterfactual().camera_losses(dec, torch.stack([ctx, torch.randn_like(ctx)], dim=1), nxt)
    assert not torch.equal(other[:, 0], other[:, 1])
    # Per-sample losses average to the decoder's batch loss when nothing is padded.
    full = torch.zeros_like(is_pad)
    g = torch.Generator().manual_seed(3)
    per_sample, _ = dec.loss(ctx, qpos, actions, full, generator=g, reduction="none")
    mean, _ = dec.loss(ctx, qpos, actions, full, generator=torch.Generator().manual_seed(3))
    assert per_sample.shape == (6,) and torch.allclose(per_sample.mean(), mean)
    # With a decoder per camera, camera v's loss is its own decoder's, with the same random numbers.
    from maeselect.models.decoders.per_view import PerViewDecoder

    second = DECODERS[decoder](context_dim=16, state_dim=S, action_dim=A, chunk_size=T)
    heads = PerViewDecoder([dec, second])
    per_cam = Counterfactual().camera_losses(heads, torch.stack([ctx, ctx], dim=1), nxt, seed=5)
    for v, head in enumerate((dec, second)):
        own, _ = head.loss(ctx, qpos, actions, is_pad, generator=torch.Generator().manual_seed(5),
                           reduction="none")
        assert torch.equal(per_cam[:, v], own)
    assert not torch.equal(per_cam[:, 0], per_cam[:, 1])


def test_counterfactual_target_and_train_views():
    losses = torch.tensor([[0.3, 0.1], [0.2, 0.5]])
    assert torch.equal(Counterfactual().target(losses), torch.tensor([[0.0, 1.0], [1.0, 0.0]]))
    soft = Counterfactual(tau=0.1).target(losses)
    assert torch.allclose(soft.sum(1), torch.ones(2)) and soft[0, 1] > soft[0, 0] and soft[1, 0] > soft[1, 1]
    with pytest.raises(ValueError, match="train_views must be one of chosen, all"):
        Counterfactual(train_views="best")
    torch.manual_seed(0)
    module = make_module(objective="counterfactual", objective_args={"train_views": "all"})
    module.set_stage(2)
    out = module.losses(make_batch(b=8))
    # theta learns from every camera: the mean over cameras is at least the per-chunk best camera's loss.
    assert float(out["next_action"].detach()) >= float(out["selector/oracle_next_action"])
    with pytest.raises(ValueError, match="unknown option.*'temp'.*valid: \\['tau', 'train_views'\\]"):
        make_module(objective="counterfactual", objective_args={"temp": 1.0})
    with pytest.raises(ValueError, match="objective 'reinforce' is not one of"):
        make_module(objective="reinforce")


def test_context_space_estimator_has_the_papers_forward():
    values = {}
    for space in ("pixels", "context"):
        torch.manual_seed(0)
        module = make_module(objective_args={"space": space})
        module.set_stage(2)
        out = module.losses(make_batch(b=8))
        values[space] = out
        assert _grads(module, out["next_action"])["selector"] > 0
    assert torch.allclose(values["pixels"]["next_action"], values["context"]["next_action"], atol=1e-6)
    assert torch.equal(values["pixels"]["choice"], values["context"]["choice"])


def test_frozen_mae_has_no_graph_and_no_mae_loss():
    with pytest.raises(ValueError, match="objective_args: \\{space: context\\}"):
        make_module(freeze_mae=True)
    torch.manual_seed(0)
    module = make_module(freeze_mae=True, objective_args={"space": "context"})
    module.set_stage(2)
    out = module.losses(make_batch(b=8))
    assert "mae" not in out
    g = _grads(module, out["total"])
    assert g["observation"] == 0 and g["selector"] > 0 and g["decoder"] > 0
    ctx = module.observation(torch.rand(2, 1, 3, H, H), torch.zeros(2, 1, dtype=torch.long), torch.rand(2, S))
    assert not ctx.requires_grad


def test_context_cache_computes_each_frame_once_and_gives_the_same_contexts():
    with pytest.raises(ValueError, match="context_cache needs model.init_args.freeze_mae: true"):
        make_module(context_cache=True)
    kw = dict(freeze_mae=True, objective="counterfactual")
    torch.manual_seed(0)
    cached = make_module(context_cache=True, **kw)
    plain = make_module(**kw)
    plain.load_state_dict(cached.state_dict())
    for m in (cached, plain):
        m.set_stage(2)
    batch = make_batch(b=4)
    torch.manual_seed(1)
    a = cached.losses(batch)
    n = len(cached.observation.cache)
    # Chunk t: one view per sample; chunk t+T: every camera. 4 samples -> 4 + 8 entries.
    assert n == 4 + 4 * len(CAMERAS)
    torch.manual_seed(1)
    b = plain.losses(batch)
    for key in ("action", "next_action", "selector_loss"):
        assert torch.allclose(a[key], b[key], atol=1e-6), key
    torch.manual_seed(2)
    cached.losses(batch)
    assert len(cached.observation.cache) <= n + 4  # only chunk t's new random views can be new
    assert cached.observation.cache_bytes() > 0


def _pretraining_file(path, mae, cameras):
    """A pretraining checkpoint in the format maeselect.pretrain writes (its mvmae entry and weights)."""
    torch.save(
        {"mvmae": {"config": dict(mae.config), "cameras": cameras},
         "state_dict": {f"mae.{k}": v for k, v in mae.state_dict().items()}},
        path,
    )
    return str(path)


def test_camera_order_is_kept_in_checkpoints_and_checked(tmp_path):
    from maeselect.checkpoints import CheckpointError

    mae = make_module(mvmae=TINY_MAE).observation.mae
    swapped = _pretraining_file(tmp_path / "lt.ckpt", mae, ["left", "top"])
    same = _pretraining_file(tmp_path / "tl.ckpt", mae, ["top", "left"])
    policy = make_module(mae_ckpt=swapped, mvmae=None)
    assert policy.observation.mae_ids.tolist() == [1, 0]
    # L_MAE gets the cameras in the MV-MAE's own order.
    images, qpos = torch.rand(2, 2, 3, H, H), torch.rand(2, S)
    torch.manual_seed(5)
    got = policy.observation.mae_loss(images, qpos)
    torch.manual_seed(5)
    want = policy.observation.mae(images[:, [1, 0]], qpos).loss
    assert torch.equal(got, want)
    ckpt = {"state_dict": policy.state_dict(), "maeselect": {"mae_cameras": ["left", "top"]}}
    # Rebuilt without the pretraining file (as a policy is loaded), the saved order comes back.
    from maeselect.checkpoints import without_dims

    rebuilt = make_module(mvmae=without_dims(dict(mae.config)))
    assert rebuilt.observation.mae_ids.tolist() == [0, 1]
    rebuilt.on_load_checkpoint(ckpt)
    rebuilt.load_state_dict(ckpt["state_dict"])
    assert rebuilt.observation.mae_ids.tolist() == [1, 0]
    # Against an MV-MAE of the other order, the checkpoint is refused, naming both orders.
    other = make_module(mae_ckpt=same, mvmae=None)
    with pytest.raises(CheckpointError, match=r"MV-MAE order \['left', 'top'\].*order \['top', 'left'\]"):
        other.on_load_checkpoint(ckpt)


def test_mark_visible_flags_only_the_seen_views_tokens_and_trains():
    """mark_visible: the seen view's tokens of C_t carry one learned vector, the estimated views'
    tokens do not; it starts at zero (the paper's C_t) and the action loss trains it."""
    torch.manual_seed(0)
    plain = make_module(objective="counterfactual")
    marked = make_module(objective="counterfactual", mark_visible=True)
    marked.load_state_dict(plain.state_dict(), strict=False)
    obs = marked.observation
    views, qpos = torch.rand(2, 1, 3, H, H), torch.rand(2, S)
    ids = torch.tensor([[0], [1]])
    assert torch.equal(obs(views, ids, qpos), plain.observation(views, ids, qpos))  # zero at the start
    with torch.no_grad():
        obs.visible_embed.fill_(1.0)
    diff = obs(views, ids, qpos) - plain.observation(views, ids, qpos)
    n_p = diff.shape[1] // len(CAMERAS)
    mae_view = obs.mae_ids[ids[:, 0]]  # view-major tokens, in the MV-MAE's view order
    for i in range(2):
        seen = slice(int(mae_view[i]) * n_p, (int(mae_view[i]) + 1) * n_p)
        assert torch.allclose(diff[i, seen], torch.ones_like(diff[i, seen]), atol=1e-6)
        other = torch.ones(diff.shape[1], dtype=torch.bool)
        other[seen] = False
        assert diff[i, other].abs().max() < 1e-6
    out = marked.losses(make_batch(b=4))
    marked.zero_grad(set_to_none=True)
    out["total"].backward()
    assert obs.visible_embed.grad is not None and obs.visible_embed.grad.abs().sum() > 0
    assert "observation.visible_embed" in marked.state_dict()
    with pytest.raises(ValueError, match="mark_visible is for observation: mae_context"):
        make_module(observation="resnet", mark_visible=True)
