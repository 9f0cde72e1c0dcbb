"""The evaluation loop with the real CheckpointPolicy around a tiny (untrained) PolicyModule.

Untrained networks do not solve the task; what is checked is the loop with the real policy:
MAE-Select is given exactly one camera a chunk, a forced camera is honoured, results repeat for
the same seeds, and a policy of another task is refused.
"""

from __future__ import annotations

import functools

import pytest
import torch

from maeselect.eval import EvalError, evaluate
from maeselect.sim import registry

TASK = "box_in_bin"


def tiny_policy(selecting: bool):
    from maeselect.models.decoders.diffusion import DiffusionDecoder
    from maeselect.models.selector import ViewSelector
    from maeselect.policy import CheckpointPolicy
    from maeselect.policy_module import PolicyModule

    task = registry.make(TASK)
    plan = task.expert_actions(0)
    task.close()
    dim = plan.shape[1]
    stats = {
        k: {
            "mean": [0.0] * dim,
            "std": [1.0] * dim,
            "min": plan.min(0).tolist(),
            "max": (plan.max(0) + 1e-3).tolist(),
        }
        for k in ("qpos", "action")
    }
    torch.manual_seed(0)
    with pytest.warns(UserWarning, match="freshly initialised"):
        module = PolicyModule(
            decoder=functools.partial(
                DiffusionDecoder, hidden_dim=32, layers=1, heads=2, num_inference_steps=2
            ),
            observation="mae_context",
            mvmae=dict(
                patch_size=8,
                embed_dim=32,
                depth=1,
                num_heads=2,
                decoder_embed_dim=32,
                decoder_depth=1,
                decoder_num_heads=2,
            ),
            selector=functools.partial(ViewSelector, hidden=32, depth=1, heads=2) if selecting else None,
            views=None if selecting else ["top"],
            cameras=["top", "left"],
            chunk_size=50,
            image_size=32,
            frame_size=32,
            task=TASK,
            state_dim=dim,
            action_dim=dim,
        )
    module.normalizer.load_stats(stats)
    policy = CheckpointPolicy(module, seed=0)
    policy.train_seeds = list(range(10))
    return policy


def test_mae_select_checkpoint_policy_through_the_loop(tmp_path):
    policy = tiny_policy(selecting=True)
    seeds = [100000, 100001]
    a = evaluate(policy, TASK, seeds, tmp_path / "a", progress=False, plot=False)
    assert a["method"] == "mae/diffusion/select" and a["views"] == "select"
    for ep in a["episodes"]:
        assert ep["renders"] == len(ep["views"]) == 6 and all(len(v) == 1 for v in ep["views"])
    b = evaluate(policy, TASK, seeds, tmp_path / "b", progress=False, plot=False)
    keep = ("seed", "success", "max_reward", "steps", "views", "renders", "reason")
    assert [{k: e[k] for k in keep} for e in a["episodes"]] == [
        {k: e[k] for k in keep} for e in b["episodes"]
    ]
    forced = evaluate(policy, TASK, seeds[:1], tmp_path / "f", views="left", progress=False, plot=False)
    assert forced["views_mode"] == "forced" and forced["episodes"][0]["views"] == [["left"]] * 6
    with pytest.raises(EvalError, match="were used for training"):
        evaluate(policy, TASK, [5], tmp_path / "s", progress=False)
    with pytest.raises(EvalError, match="trained on task 'box_in_bin'"):
        evaluate(policy, "box_in_cabinet", seeds, tmp_path / "c", progress=False)


def test_fixed_view_checkpoint_policy_gets_its_view(tmp_path):
    policy = tiny_policy(selecting=False)
    report = evaluate(policy, TASK, [100000], tmp_path, progress=False, plot=False)
    assert report["views"] == ["top"] and report["episodes"][0]["views"] == [["top"]] * 6
    with pytest.raises(EvalError, match=r"trained on \['top'\]"):
        evaluate(policy, TASK, [100000], tmp_path / "x", views="left", progress=False)
