"""bench/view_oracle.py and bench/view_schedule.py on a real (tiny) view-choosing checkpoint, real
held-out demonstrations and real closed-loop episodes."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from bench import filmstrip, phase_error, selector_rollouts, view_oracle, view_schedule

ROOT = Path(__file__).resolve().parents[2]

sys.path.insert(0, str(ROOT / "tests" / "policy"))

from policy_parts import bin_datamodule, bin_module, collect_bin, fit_tiny  # noqa: E402

SIZE = 32


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("viewchoice")
    module = bin_module(objective="counterfactual", stage_two_at=0.5)
    dm = bin_datamodule(collect_bin(tmp / "data"))
    path = fit_tiny(module, dm, tmp, epochs=2)
    return path, tmp


def test_oracle_reports_every_phase_and_the_signal(ckpt, tmp_path, monkeypatch):
    path, tmp = ckpt
    monkeypatch.setattr(view_oracle, "RESULTS", tmp_path)
    assert (
        view_oracle.main(
            [
                "--ckpt",
                str(path),
                "--episodes",
                "2",
                "--draws",
                "2",
                "--stride",
                "20",
                "--work",
                str(tmp / "work"),
                "--name",
                "tiny",
            ]
        )
        == 0
    )
    rep = json.loads((tmp_path / "view_oracle_box_in_bin_tiny.json").read_text())
    # The held-out demonstrations replay in the simulator (their phases are real); the actions are
    # stored as float32, so the replay drifts by at most a few milliradians over an episode.
    assert rep["heldout"]["replay_max_qpos_deviation"] < 1e-2
    allp = rep["phases"]["all"]
    assert allp["n"] == rep["chunk_pairs"] > 0
    assert sum(allp["best_fraction"].values()) == pytest.approx(1.0, abs=1e-3)
    # Taking the per-chunk best camera can never lose to any fixed camera.
    assert allp["oracle_loss"] <= min(allp["mean_loss"].values()) + 1e-9
    assert sum(p["n"] for k, p in rep["phases"].items() if k != "all") == allp["n"]
    for space in ("pixel", "context"):
        s = rep["straight_through"][space]
        assert s["sign_agreement"] is None or 0 <= s["sign_agreement"] <= 1
    assert "corr_with_mean_intensity_term" in rep["straight_through"]["pixel"]
    assert 0 <= rep["selector_gt_vs_predicted_chunk"]["same_choice"] <= 1  # its selector trained
    assert (tmp_path / "view_oracle_box_in_bin_tiny.png").read_bytes().startswith(b"\x89PNG")


def test_schedules_drive_the_cameras(ckpt, tmp_path, monkeypatch):
    path, tmp = ckpt
    monkeypatch.setattr(view_schedule, "RESULTS", tmp_path)
    args = [
        "--ckpt",
        str(path),
        "--schedules",
        "fixed:left,time:2:top>left",
        "--episodes",
        "1",
        "--work",
        str(tmp / "work"),
        "--name",
        "tiny",
    ]
    assert view_schedule.main(args) == 0
    rep = json.loads((tmp_path / "view_schedule_box_in_bin_tiny.json").read_text())
    fixed, timed = rep["schedules"]["fixed:left"], rep["schedules"]["time:2:top>left"]
    assert fixed["view_counts"]["overall"]["top"] == 0 and fixed["view_counts"]["overall"]["left"] > 0
    per_chunk = timed["view_counts"]["overall"]
    assert per_chunk["top"] == 2 and per_chunk["left"] > 0  # two chunks on top, then left
    with pytest.raises(SystemExit, match="not among the policy's"):
        view_schedule.main([*args[:2], "--schedules", "fixed:wrist", *args[4:]])

    # A rerun keeps finished schedules of the same weights, and runs them again for new weights at
    # the same path (a row trained again).
    import shutil

    import torch

    same = tmp_path / "policy.ckpt"
    shutil.copy(path, same)
    args = [*args[:1], str(same), *args[2:]]
    assert view_schedule.main(args) == 0
    out = tmp_path / "view_schedule_box_in_bin_tiny.json"
    rep = json.loads(out.read_text())
    planted = {**rep, "schedules": {**rep["schedules"], "fixed:left": {**fixed, "successes": 999}}}
    out.write_text(json.dumps(planted))
    assert view_schedule.main(args) == 0
    assert json.loads(out.read_text())["schedules"]["fixed:left"]["successes"] == 999
    state = torch.load(same, map_location="cpu", weights_only=False)
    state["global_step"] = int(state.get("global_step", 0)) + 1
    torch.save(state, same)
    assert view_schedule.main(args) == 0
    again = json.loads(out.read_text())
    assert again["schedules"]["fixed:left"]["successes"] <= 1 and again["ckpt_sha256"] != rep["ckpt_sha256"]


def test_then_ckpt_hands_over_to_a_second_policy_at_the_switch(ckpt):
    """With a second policy, a time schedule's first chunk comes from the first policy and every later
    one from the second, on the second camera; the second's cameras are checked."""
    from maeselect.contract import Observation
    from maeselect.policy import CheckpointPolicy

    path, _ = ckpt
    first, then = CheckpointPolicy.from_checkpoint(str(path)), CheckpointPolicy.from_checkpoint(str(path))
    calls = []
    for name, p in (("first", first), ("then", then)):
        act = p.act
        p.act = lambda obs, act=act, name=name: calls.append(name) or act(obs)
    wrapped = view_schedule.Scheduled(first, "time:1:left>top", then)
    assert wrapped.reset(100000) == ["left"]
    qpos, seen, views = np.zeros(7, np.float32), ["left"], []
    for k in range(3):  # each chunk observes the camera the previous one asked for
        frames = {seen[0]: np.zeros((SIZE, SIZE, 3), np.uint8)}
        seen = wrapped.act(Observation(frames, qpos, step=k * first.chunk_size)).next_views
        views.append(seen)
    assert calls == ["first", "then", "then"] and views == [["top"], ["top"], ["top"]]
    with pytest.raises(SystemExit, match="grasp: or time:"):
        view_schedule.Scheduled(first, "fixed:left", then)
    then.cameras = ["left"]
    with pytest.raises(SystemExit, match="--then-ckpt policy's"):
        view_schedule.Scheduled(first, "time:1:left>top", then)


def test_expert_schedule_plays_the_experts_first_chunks_then_the_policy(ckpt):
    from maeselect.contract import Observation
    from maeselect.eval.expert_policy import ExpertPolicy
    from maeselect.policy import CheckpointPolicy

    path, _ = ckpt
    policy = CheckpointPolicy.from_checkpoint(str(path))
    wrapped = view_schedule.Scheduled(policy, "expert:1:left")
    assert wrapped.reset(100000) == ["left"]
    frames = {"left": np.zeros((SIZE, SIZE, 3), np.uint8)}
    qpos = np.zeros(7, np.float32)
    expert = ExpertPolicy("box_in_bin", ["left"], policy.chunk_size, SIZE)
    expert.reset(100000)
    first = wrapped.act(Observation(frames, qpos, step=0))
    np.testing.assert_array_equal(first.actions, expert.chunk(0))
    second = wrapped.act(Observation(frames, qpos, step=policy.chunk_size))
    assert not np.allclose(second.actions, expert.chunk(policy.chunk_size))  # the policy's, untrained
    assert second.next_views == ["left"]
    held = view_schedule.Scheduled(policy, "expert:1:hold")
    held.reset(100000)
    held.act(Observation(frames, qpos, step=0))
    still = held.act(Observation(frames, qpos, step=policy.chunk_size)).actions
    np.testing.assert_array_equal(still, np.repeat(expert.chunk(0)[-1:], policy.chunk_size, 0))


def test_leave_one_out_baseline_and_the_gradients_direction():
    """RLOO: each run against its seed's other runs; a positive advantage raises the drawn camera's
    probability (a real selector, Adam steps on L_psi)."""
    import torch

    from maeselect.eval.selector_rollouts import Trace, draw_probs, leave_one_out, policy_gradient_loss
    from maeselect.models.selector import ViewSelector

    r = torch.tensor([[1.0, 3.0, 2.0], [0.0, 0.0, 0.0]])
    assert torch.allclose(leave_one_out(r), torch.tensor([[-1.5, 1.5, 0.0], [0.0, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="at least 2 runs"):
        leave_one_out(torch.zeros(3, 1))
    torch.manual_seed(0)
    sel = ViewSelector(16, 3, 4, 2, hidden=16, depth=1, heads=2)
    context, chunk = torch.randn(1, 5, 16), torch.randn(1, 4, 3)
    traces = [Trace([context] * 3, [chunk] * 3, [v] * 3) for v in (0, 1)]
    opt = torch.optim.Adam(sel.parameters(), lr=1e-2)
    before = float(sel(context, chunk).softmax(-1)[0, 1].detach())
    for _ in range(20):
        opt.zero_grad()
        policy_gradient_loss(sel, traces, torch.tensor([-1.0, 1.0])).backward()
        opt.step()
    assert float(sel(context, chunk).softmax(-1)[0, 1].detach()) > max(0.9, before)
    # A floor keeps every camera drawn however sure the selector is, and L_psi is the mixture's.
    probs = draw_probs(torch.tensor([[30.0, -30.0]]), floor=0.1)
    assert torch.allclose(probs, torch.tensor([[0.9, 0.1]])) and torch.allclose(probs.sum(-1), torch.ones(1))
    with pytest.raises(ValueError, match=r"floor must be in \[0, 1/2\)"):
        draw_probs(torch.zeros(1, 2), floor=0.5)
    floored = policy_gradient_loss(sel, traces, torch.tensor([-1.0, 1.0]), floor=0.2)
    unfloored = policy_gradient_loss(sel, traces, torch.tensor([-1.0, 1.0]))
    assert float(floored.detach()) != float(unfloored.detach())


def test_credit_after_each_choice_judges_a_choice_by_what_followed_it():
    """credit="after": choice k earns R - s_{k+1}, against the seed's other runs at the same query
    (0 where a run had ended); a choice made after the episode's last gain has nothing to earn, so
    its advantage is the baseline's alone. One advantage per choice drives the loss."""
    import torch

    from maeselect.eval.selector_rollouts import (
        Trace,
        after_each_choice,
        policy_gradient_loss,
        train_selector,
    )
    from maeselect.models.selector import ViewSelector

    # Seed of two runs: run 0 reaches stage 3 (gains at its 2nd and 3rd queries); run 1 stays at 1.
    returns = [3.0, 1.0]
    stages = [[1.0, 3.0, 3.0], [1.0, 1.0]]
    adv = after_each_choice(returns, stages, runs=2)
    assert [a.tolist() for a in adv] == [[2.0, 0.0, 0.0], [-2.0, 0.0]]
    # The per-episode credit would give every choice of run 0 the same +2: here only the first.
    with pytest.raises(ValueError, match="not whole seeds of 2"):
        after_each_choice([1.0, 2.0, 3.0], [[], [], []], runs=2)
    torch.manual_seed(0)
    sel = ViewSelector(16, 3, 4, 2, hidden=16, depth=1, heads=2)
    context, chunk = torch.randn(1, 5, 16), torch.randn(1, 4, 3)
    traces = [Trace([context] * 3, [chunk] * 3, [1, 0, 0]), Trace([context] * 2, [chunk] * 2, [0, 1])]
    per_choice = policy_gradient_loss(sel, traces, adv)
    logp = sel(context, chunk).log_softmax(-1)[0]
    expected = -(2.0 * logp[1] - 2.0 * logp[0]) / 2
    assert torch.allclose(per_choice, expected)
    selecting = type("Selecting", (), {"selecting": True})()
    with pytest.raises(ValueError, match=r"credit must be one of \['episode', 'after'\]"):
        train_selector(selecting, None, [0], credit="chunk")


def test_selector_trained_from_episodes_is_saved_and_evaluated(ckpt, tmp_path, monkeypatch):
    """bench/selector_rollouts.py on a real tiny checkpoint: closed-loop training episodes, the
    trained selector saved where loading finds it (policy and EMA weights), evaluated before/after."""
    import torch

    from maeselect.eval.selector_rollouts import save_with_selector
    from maeselect.policy import CheckpointPolicy

    path, tmp = ckpt
    monkeypatch.setattr(selector_rollouts, "RESULTS", tmp_path)
    args = ["--ckpt", str(path), "--updates", "2", "--runs", "2", "--seeds-per-update", "1"]
    args += ["--episodes", "2", "--work", str(tmp / "work"), "--name", "tiny", "--credit", "after"]
    assert selector_rollouts.main(args) == 0
    rep = json.loads((tmp_path / "selector_rollouts_box_in_bin_tiny.json").read_text())
    assert rep["settings"]["credit"] == "after"  # each choice credited with what followed it
    assert [h["update"] for h in rep["history"]] == [0, 1]
    assert all(h["episodes"] == 2 and abs(sum(h["view_share"].values()) - 1) < 1e-3 for h in rep["history"])
    assert rep["before"]["n_episodes"] == rep["after"]["n_episodes"] == 2
    for picture in ("curve", "views"):
        assert (tmp_path / f"selector_rollouts_box_in_bin_tiny_{picture}.png").stat().st_size > 0
    # What is saved is what loads: the EMA copy is overwritten too, or loading would undo training.
    policy = CheckpointPolicy.from_checkpoint(str(path))
    with torch.no_grad():
        for p in policy.module.selector.parameters():
            p.add_(1.0)
    moved = {k: v.clone() for k, v in policy.module.selector.state_dict().items()}
    save_with_selector(path, tmp_path / "moved.ckpt", policy.module, {"test": True})
    again = CheckpointPolicy.from_checkpoint(str(tmp_path / "moved.ckpt"))
    assert all(torch.equal(again.module.selector.state_dict()[k], v) for k, v in moved.items())
    with pytest.raises(SystemExit, match="overlap the evaluation seeds"):
        selector_rollouts.main([*args, "--train-seed", "100001"])


def test_filmstrip_shows_each_policy_at_the_same_steps_of_one_seed(ckpt, tmp_path):
    """One row per checkpoint, one frame per step, from the same seed; a step past the episode and a
    missing checkpoint are refused by name."""
    import imageio.v3 as iio

    path, _ = ckpt
    out = tmp_path / "strip.png"
    rows = ["--ckpt", f"left={path}", "--ckpt", str(path)]
    args = [*rows, "--seed", "100003", "--views", "left", "--steps", "0,20,40", "--out", str(out)]
    assert filmstrip.main(args) == 0
    rec = json.loads(out.with_suffix(".json").read_text())
    assert [r["label"] for r in rec["rows"]] == ["left", "tiny"]  # a bare path: its run folder's name
    assert rec["seed"] == 100003 and rec["steps"] == [0, 20, 40] and rec["task"] == "box_in_bin"
    assert rec["rows"][0]["success"] == rec["rows"][1]["success"]  # same policy, same seed
    picture = iio.imread(out)
    assert picture.shape[1] > 2 * picture.shape[0]  # three frames a row, two rows
    with pytest.raises(SystemExit, match="--steps \\[100000\\]"):
        filmstrip.main([*rows[:2], "--steps", "0,100000", "--out", str(out)])
    with pytest.raises(SystemExit, match="--ckpt 'x=/nowhere.ckpt'"):
        filmstrip.main(["--ckpt", "x=/nowhere.ckpt", "--out", str(out)])
    import torch

    other = torch.load(path, map_location="cpu", weights_only=False)
    for part in (other["hyper_parameters"], other["maeselect"]["spec"]):  # a policy of another task
        part["task"] = "box_in_cabinet"
    torch.save(other, tmp_path / "cabinet.ckpt")
    with pytest.raises(SystemExit, match="different tasks.*box_in_cabinet"):
        filmstrip.main([*rows[:2], "--ckpt", f"cab={tmp_path / 'cabinet.ckpt'}", "--out", str(out)])


def test_result_files_are_named_by_the_run_folder_or_the_file():
    """The bench scripts name their JSON by the checkpoint's run (Lightning's layout), and a
    checkpoint kept elsewhere by its file name instead of failing on a short path."""
    from maeselect.checkpoints import run_name

    assert run_name("repro/t/epochs16/runs/mae_select_cf/version_0/checkpoints/last.ckpt") == "mae_select_cf"
    assert run_name("bench/mvmae/box_in_bin.ckpt") == "box_in_bin"
    assert run_name("last.ckpt") == "last"
    assert run_name("a/b/c/d/last.ckpt") == "last"  # four parts, but not a run folder


def test_phase_error_pairs_policies_on_the_same_chunks_and_draws(ckpt, tmp_path, monkeypatch):
    """Per-phase offline error on held-out demonstrations: a policy against itself differs by exactly
    zero (same chunks, same random numbers); a camera the policy lacks is refused by name."""
    path, tmp = ckpt
    monkeypatch.setattr(phase_error, "RESULTS", tmp_path)
    common = ["--episodes", "2", "--stride", "20", "--draws", "2", "--samples", "1"]
    common += ["--work", str(tmp / "work")]
    args = ["--ckpt", f"a={path}", "--ckpt", f"b={path}", "--view", "left", "--name", "tiny", *common]
    assert phase_error.main(args) == 0
    rep = json.loads((tmp_path / "phase_error_box_in_bin_tiny.json").read_text())
    assert rep["view"] == "left" and sum(rep["chunks_per_phase"].values()) == rep["chunks"] > 0
    a, b = rep["policies"]["a"], rep["policies"]["b"]
    assert a["l1"]["all"] > 0 and a["loss"]["all"] > 0
    assert a["l1"]["per_phase"] == b["l1"]["per_phase"]
    for metric in ("l1", "loss"):
        for phase, d in b[metric]["minus_a"].items():
            assert d == {"mean": 0.0, "ci95": [0.0, 0.0]}, (metric, phase)
    with pytest.raises(SystemExit, match="--view 'front': the policy's cameras are \\['top', 'left'\\]"):
        phase_error.main(["--ckpt", str(path), "--view", "front", "--name", "x", *common])
    with pytest.raises(SystemExit, match="labels must differ"):
        phase_error.main(["--ckpt", f"a={path}", "--ckpt", f"a={path}", "--view", "left", "--name", "x"])
