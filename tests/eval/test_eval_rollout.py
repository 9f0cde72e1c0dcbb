"""The closed-loop evaluation loop on real MuJoCo tasks: success bookkeeping, renders, reports, resume."""

from __future__ import annotations

import json

import imageio.v2 as imageio
import numpy as np
import pytest
from eval_policies import BadActionPolicy, InterruptingPolicy, RuleSelectPolicy, StandIn

from maeselect.eval import EvalError, ExpertPolicy, check_compatible, check_seeds, evaluate, parse_views
from maeselect.eval.ensemble import TemporalEnsemble
from maeselect.eval.rollout import VIDEO_SIZE
from maeselect.sim import registry

EPISODE_FIELDS = {
    "seed",
    "success",
    "max_reward",
    "steps",
    "views",
    "chunk_starts",
    "chunk_stages",
    "renders",
    "video_renders",
    "reason",
    "wall_time_s",
    "timing",
    "video",
}
REPORT_FIELDS = {
    "task",
    "method",
    "checkpoint",
    "views",
    "views_mode",
    "cameras",
    "complete",
    "n_episodes",
    "successes",
    "success_rate",
    "ci95",
    "mean_max_reward",
    "max_reward",
    "stage_fractions",
    "view_counts",
    "renders",
    "renders_per_step",
    "video_renders",
    "steps",
    "episode_len",
    "abnormal_episodes",
    "wall_time_s",
    "timing",
    "seeds",
    "settings",
    "episodes",
    "plot",
}


def replay_success(task_id: str, seed: int) -> tuple[bool, float]:
    """The expert's outcome replayed directly (as collection does), without the evaluation loop."""
    task = registry.make(task_id)
    try:
        plan = task.expert_actions(seed)
        task.reset(seed)
        solved, best = False, 0.0
        for a in plan:
            res = task.step(a)
            solved, best = solved or res.success, max(best, res.reward)
        return solved, best
    finally:
        task.close()


def strip_times(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in ("wall_time_s", "timing")} for r in records]


def test_expert_through_the_loop_reproduces_its_success(tiny, tmp_path):
    seeds = range(0, 8)  # seeds 3 and 7 fail by the tiny expert's design
    report = evaluate(ExpertPolicy(tiny, chunk_size=20), tiny, seeds, tmp_path, progress=False)
    direct = [replay_success(tiny, s) for s in seeds]
    assert [e["success"] for e in report["episodes"]] == [d[0] for d in direct]
    assert [e["max_reward"] for e in report["episodes"]] == [d[1] for d in direct]
    assert report["successes"] == sum(d[0] for d in direct) == 6
    assert report["success_rate"] == 0.75
    assert report["stage_fractions"] == {"touched": 1.0, "on_goal": 0.75}


@pytest.mark.parametrize("task_id", ["insertion", "box_in_bin"])
def test_expert_reproduces_success_on_a_real_task(task_id, tmp_path):
    seeds = [0, 1]
    report = evaluate(
        ExpertPolicy(task_id, chunk_size=100, image_size=32),
        task_id,
        seeds,
        tmp_path,
        progress=False,
        plot=False,
    )
    direct = [replay_success(task_id, s) for s in seeds]
    assert [e["success"] for e in report["episodes"]] == [d[0] for d in direct]
    assert [e["max_reward"] for e in report["episodes"]] == [d[1] for d in direct]
    task = registry.make(task_id)
    chunks = -(-task.episode_len // 100)
    task.close()
    assert all(e["renders"] == chunks and e["steps"] == task.episode_len for e in report["episodes"])


def test_only_the_selected_camera_is_rendered(tiny, tmp_path):
    policy = RuleSelectPolicy(tiny, chunk_size=20)
    report = evaluate(policy, tiny, range(4), tmp_path / "a", progress=False, plot=False)
    for ep in report["episodes"]:
        assert len(ep["views"]) == 3 == len(ep["chunk_starts"])  # 60 steps / 20
        assert ep["renders"] == len(ep["views"])  # one frame a chunk, never all cameras
        assert all(len(v) == 1 for v in ep["views"])
    assert report["renders_per_step"] == pytest.approx(1 / 20)
    assert policy.seen == report["episodes"][-1]["views"]  # what it was given is what is reported
    # The selection actually moves between cameras (else this test would prove little).
    used = {v[0] for ep in report["episodes"] for v in ep["views"]}
    assert len(used) >= 2

    # Recording video renders every camera each step for the video only, at a watchable size
    # (VIDEO_SIZE); the policy's count and its 32 px frames are unchanged.
    class Sizes(RuleSelectPolicy):
        def act(self, obs):
            self.sizes.update(img.shape for img in obs.images.values())
            return super().act(obs)

    watched = Sizes(tiny, chunk_size=20)
    watched.sizes = set()
    video = evaluate(watched, tiny, range(2), tmp_path / "v", video=True, progress=False)
    assert watched.sizes == {(32, 32, 3)}
    assert strip_times(video["episodes"])[0]["views"] == strip_times(report["episodes"])[0]["views"]
    for ep in video["episodes"]:
        assert ep["renders"] == len(ep["views"])
        assert ep["video_renders"] == (ep["steps"] + 1) * 3
        frames = imageio.mimread(tmp_path / "v" / ep["video"])
        assert len(frames) == ep["steps"] + 1
        assert frames[0].shape == (VIDEO_SIZE, 3 * VIDEO_SIZE + 2 * 2, 3)
    header = lambda d: json.loads((d / "episodes.jsonl").read_text().splitlines()[0])["header"]  # noqa: E731
    assert header(tmp_path / "v")["video_size"] == VIDEO_SIZE and "video_size" not in header(tmp_path / "a")
    # The size is the caller's to choose, and a rerun at another size does not mix into the folder.
    small = evaluate(
        RuleSelectPolicy(tiny, chunk_size=20), tiny, [0], tmp_path / "s", video=True, video_size=48,
        progress=False, plot=False,
    )  # fmt: skip
    assert imageio.mimread(tmp_path / "s" / small["episodes"][0]["video"])[0].shape == (48, 3 * 48 + 4, 3)
    with pytest.raises(EvalError, match="video_size"):
        evaluate(RuleSelectPolicy(tiny, chunk_size=20), tiny, [0, 1], tmp_path / "s", video=True,
                 progress=False, plot=False)  # fmt: skip


def test_fixed_two_views_render_two_frames_a_chunk(tiny, tmp_path):
    policy = ExpertPolicy(tiny, views=["top", "side"], chunk_size=20)
    report = evaluate(policy, tiny, [0], tmp_path, progress=False, plot=False)
    ep = report["episodes"][0]
    assert ep["views"] == [["top", "side"]] * 3 and ep["renders"] == 6
    assert report["view_counts"]["overall"] == {"top": 3, "side": 3, "front": 0}
    assert report["view_counts"]["sets"] == {"top+side": 3}


def test_eval_json_has_every_field(tiny, tmp_path):
    report = evaluate(
        RuleSelectPolicy(tiny, chunk_size=20),
        tiny,
        range(3),
        tmp_path,
        progress=False,
        checkpoint="some.ckpt",
    )
    on_disk = json.loads((tmp_path / "eval.json").read_text())
    assert on_disk == json.loads(json.dumps(report))
    assert REPORT_FIELDS <= set(on_disk)
    assert all(EPISODE_FIELDS <= set(e) for e in on_disk["episodes"])
    assert on_disk["checkpoint"] == "some.ckpt" and on_disk["views"] == "select" and on_disk["complete"]
    assert on_disk["n_episodes"] == 3 and len(on_disk["ci95"]) == 2
    assert on_disk["ci95"][0] <= on_disk["success_rate"] <= on_disk["ci95"][1]
    assert set(on_disk["timing"]) == {"physics_s", "rendering_s", "policy_s", "video_s"}
    assert len(on_disk["view_counts"]["per_chunk"]) == 3
    assert sum(on_disk["view_counts"]["per_chunk"][0].values()) == 3  # one camera per episode at chunk 0
    # Each chunk is filed under the phase it started in; the first always under "start".
    per_stage = on_disk["view_counts"]["per_stage"]
    assert list(per_stage)[0] == "start" and len(per_stage) == 1 + on_disk["max_reward"]
    assert sum(map(sum, (d.values() for d in per_stage.values()))) == 9
    for ep in on_disk["episodes"]:
        assert ep["chunk_stages"][0] == 0 and ep["chunk_stages"] == sorted(ep["chunk_stages"])
        assert max(ep["chunk_stages"]) <= ep["max_reward"]
    assert (tmp_path / "views.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary files left


def test_same_policy_and_seeds_give_the_same_episodes(tiny, tmp_path):
    a = evaluate(RuleSelectPolicy(tiny), tiny, range(10, 14), tmp_path / "a", progress=False, plot=False)
    b = evaluate(RuleSelectPolicy(tiny), tiny, range(10, 14), tmp_path / "b", progress=False, plot=False)
    assert strip_times(a["episodes"]) == strip_times(b["episodes"])
    # Seeds not episodes order: the same seed in another list meets the same initial state.
    c = evaluate(RuleSelectPolicy(tiny), tiny, [12], tmp_path / "c", progress=False, plot=False)
    assert strip_times(c["episodes"]) == strip_times(a["episodes"][2:3])


def test_incompatible_policy_is_refused(tiny):
    task = registry.make(tiny)
    try:
        with pytest.raises(EvalError, match="trained on task 'insertion'"):
            check_compatible(StandIn(task="insertion"), task)
        with pytest.raises(EvalError, match=r"cameras \['wrist'\].*the task has \['front', 'side', 'top'\]"):
            check_compatible(StandIn(cameras=["top", "wrist"]), task)
        with pytest.raises(EvalError, match="action_dim = 14"):
            check_compatible(StandIn(action_dim=14), task)
        with pytest.raises(EvalError, match="image_size"):
            check_compatible(StandIn(image_size=0), task)
        # --views overrides.
        assert check_compatible(StandIn(), task, "select") is None
        assert check_compatible(StandIn(), task, "side") == ["side"]
        with pytest.raises(EvalError, match=r"valid --views: \['select', 'top', 'side'\]"):
            check_compatible(StandIn(), task, "front")
        with pytest.raises(EvalError, match="one camera a chunk"):
            check_compatible(StandIn(), task, "top,side")
        fixed = StandIn(selecting=False, views=["top"], method="mae/diffusion/top")
        assert check_compatible(fixed, task, "top") == ["top"]
        with pytest.raises(EvalError, match=r"trained on \['top'\]"):
            check_compatible(fixed, task, "side")
        with pytest.raises(EvalError, match="--views select needs a view-selecting policy"):
            check_compatible(fixed, task, "select")
    finally:
        task.close()
    with pytest.raises(EvalError, match="names a camera twice"):
        parse_views("top,top")
    with pytest.raises(EvalError, match="trained on task"):
        evaluate(StandIn(task="insertion"), tiny, [0], "unused", progress=False)


def test_training_seeds_are_refused(tiny):
    with pytest.raises(EvalError, match=r"3 evaluation seed\(s\) were used.*--seed 10"):
        check_seeds(StandIn(train_seeds=list(range(10))), range(7, 12))
    assert check_seeds(StandIn(train_seeds=list(range(10))), range(10, 12)) == [10, 11]
    with pytest.warns(UserWarning, match="could not check"):
        check_seeds(StandIn(), [1])
    with pytest.raises(EvalError, match="repeat"):
        check_seeds(StandIn(train_seeds=[]), [1, 1])


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_action_ends_the_episode_and_the_evaluation_goes_on(tiny, tmp_path, value):
    policy = BadActionPolicy(tiny, bad_seeds={1}, value=value, at=20, chunk_size=20)
    report = evaluate(policy, tiny, [0, 1, 2], tmp_path, progress=False, plot=False)
    ok0, bad, ok2 = report["episodes"]
    assert bad["reason"] == "non-finite action (NaN or inf) from the policy at step 20"
    assert not bad["success"] and bad["steps"] == 20
    assert ok0["reason"] is None and ok2["reason"] is None and ok0["success"] and ok2["success"]
    assert report["abnormal_episodes"] == 1 and report["successes"] == 2


def register_variant(monkeypatch, name: str, cls) -> None:
    import tiny_task

    monkeypatch.setattr(tiny_task, cls.__name__, cls, raising=False)
    monkeypatch.setitem(registry.TASKS, name, f"tiny_task:{cls.__name__}")


def test_unstable_simulation_ends_the_episode_and_the_evaluation_goes_on(tiny, tmp_path, monkeypatch):
    import tiny_task

    class Unclamped(tiny_task.TinyTask):
        """The tiny task with its actuators' control limits removed: a huge target diverges."""

        task_id = "tiny_unclamped"

        def _build(self):
            model, data = super()._build()
            model.actuator_ctrllimited[:] = 0
            return model, data

    register_variant(monkeypatch, "tiny_unclamped", Unclamped)
    policy = BadActionPolicy("tiny_unclamped", bad_seeds={1}, value=1e30, at=20, chunk_size=20)
    report = evaluate(policy, "tiny_unclamped", [0, 1, 2], tmp_path, progress=False, plot=False)
    ok0, bad, ok2 = report["episodes"]
    assert bad["reason"].startswith("unstable at step 21: ")
    assert "NaN" in bad["reason"] or "MuJoCo warning" in bad["reason"]
    assert not bad["success"] and bad["steps"] == 21
    assert ok0["success"] and ok2["success"] and ok2["reason"] is None  # the next reset clears the warnings
    assert report["abnormal_episodes"] == 1


def test_saturating_actions_are_not_instability(tiny, tmp_path):
    # Finite but huge targets are clamped by the actuators' ctrlrange: the simulation stays sound,
    # so the episode runs to its end (a failure of the policy, not of the simulator).
    policy = BadActionPolicy(tiny, bad_seeds={0}, value=1e30, at=20, chunk_size=20)
    ep = evaluate(policy, tiny, [0], tmp_path, progress=False, plot=False)["episodes"][0]
    assert ep["reason"] is None and ep["steps"] == 60


def test_physics_exception_ends_the_episode(tiny, tmp_path, monkeypatch):
    import tiny_task

    class Fragile(tiny_task.TinyTask):
        task_id = "tiny_fragile"

        def _apply_action(self, action):
            if abs(action[0]) > 10:
                raise RuntimeError("solver blew up")
            super()._apply_action(action)

    register_variant(monkeypatch, "tiny_fragile", Fragile)
    policy = BadActionPolicy("tiny_fragile", bad_seeds={0}, value=50.0, at=40, chunk_size=20)
    report = evaluate(policy, "tiny_fragile", [0, 1], tmp_path, progress=False, plot=False)
    bad, ok = report["episodes"]
    assert bad["reason"] == "physics error at step 40: RuntimeError: solver blew up" and not bad["success"]
    assert ok["reason"] is None and ok["success"]


def test_interrupted_evaluation_resumes(tiny, tmp_path):
    seeds = range(0, 6)
    stopper = InterruptingPolicy(tiny, stop_seed=3, chunk_size=20)
    with pytest.raises(KeyboardInterrupt):
        evaluate(stopper, tiny, seeds, tmp_path / "r", progress=False, plot=False)
    partial = json.loads((tmp_path / "r" / "eval.json").read_text())
    assert not partial["complete"] and partial["seeds"] == [0, 1, 2]
    lines = (tmp_path / "r" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 4 and "header" in json.loads(lines[0])
    with (tmp_path / "r" / "episodes.jsonl").open("a") as f:
        f.write('{"seed": 3, "succ')  # a line cut short by the kill: must be ignored

    resumed_policy = InterruptingPolicy(tiny, stop_seed=-1, chunk_size=20)
    resumed = evaluate(resumed_policy, tiny, seeds, tmp_path / "r", progress=False, plot=False)
    assert resumed_policy.resets == [3, 4, 5]  # finished episodes were not rerun
    fresh = evaluate(
        ExpertPolicy(tiny, chunk_size=20), tiny, seeds, tmp_path / "f", progress=False, plot=False
    )
    assert resumed["complete"] and strip_times(resumed["episodes"]) == strip_times(fresh["episodes"])

    with pytest.raises(EvalError, match="other settings.*chunk_size"):
        evaluate(ExpertPolicy(tiny, chunk_size=30), tiny, seeds, tmp_path / "r", progress=False)
    again = evaluate(
        ExpertPolicy(tiny, chunk_size=30),
        tiny,
        seeds,
        tmp_path / "r",
        progress=False,
        plot=False,
        resume=False,
    )
    assert again["settings"]["chunk_size"] == 30


def test_temporal_ensemble_weights_and_loop(tiny, tmp_path):
    ens = TemporalEnsemble(k=0.5)
    ens.add(0, np.array([[0.0], [10.0], [20.0]]))
    ens.add(1, np.array([[1.0], [11.0], [21.0]]))
    w = np.exp(-0.5 * np.arange(2))
    assert ens.action(1)[0] == pytest.approx((w[0] * 10.0 + w[1] * 1.0) / w.sum())  # oldest weighs most
    assert ens.action(3)[0] == pytest.approx(21.0)  # only the newer chunk covers step 3
    with pytest.raises(ValueError, match="covers step 4"):
        ens.action(4)

    report = evaluate(
        ExpertPolicy(tiny, chunk_size=20),
        tiny,
        [0, 3],
        tmp_path,
        progress=False,
        plot=False,
        temporal_ensemble=0.01,
    )
    plain = [replay_success(tiny, s) for s in (0, 3)]
    assert [e["success"] for e in report["episodes"]] == [p[0] for p in plain]  # identical chunks average out
    for ep in report["episodes"]:
        assert ep["renders"] == ep["steps"] == 60 and len(ep["views"]) == 60  # a query (and a frame) per step
