"""bench/gpu.sh: its tiny mode end to end on the CPU (bf16 mixed precision, DataLoader workers, the
medium-size reproduce.py rows and their evaluation), and the summary of a call whose step failed."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

from bench import cpu_rows, gpu_run, perf, policy_speed, reproduce
from bench.paths import ROOT


@pytest.mark.slow  # collection, pretraining, 5 + 3 fits and evaluation: minutes on 2 cores
def test_tiny_call_writes_every_result(tmp_path):
    out, work = tmp_path / "out", tmp_path / "work"
    env = {**os.environ, "OUT": str(out), "WORK": str(work), "PY": sys.executable, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        ["bash", str(ROOT / "bench" / "gpu.sh"), "--tiny"], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    summary = json.loads((out / "gpu.json").read_text())
    assert summary["all_steps_ok"]
    assert [s["step"] for s in summary["steps"]] == ["train_speed", "medium"]
    rows = {r["method"]: r for r in summary["train_speed"]}
    assert sorted(rows) == sorted(reproduce_methods())
    for r in rows.values():
        assert r["precision"] == "bf16-mixed" and r["num_workers"] == 1 and r["train_samples_per_s"] > 0
    medium = summary["medium"]
    assert sorted(medium["rows"]) == ["mae_diffusion_left", "mae_diffusion_top", "mae_select"]
    assert medium["best_fixed_view"]["row"] in ("mae_diffusion_left", "mae_diffusion_top")
    assert 0.0 <= medium["mae_select"]["success_rate"] <= 1.0
    assert "mae_select_minus_best_fixed" in medium
    assert (out / "BENCHMARKS_gpu.md").exists()


def reproduce_methods() -> list[str]:
    return list(cpu_rows.BY_KEY)


def test_summary_reports_a_timed_out_step(tmp_path):
    (tmp_path / "steps.jsonl").write_text(
        json.dumps({"step": "train_speed", "rc": 0, "wall_s": 50, "limit_s": 120})
        + "\n"
        + json.dumps({"step": "medium", "rc": 124, "wall_s": 240, "limit_s": 240})
        + "\n"
    )
    assert gpu_run.main(["summary", "--out", str(tmp_path)]) == 1
    summary = json.loads((tmp_path / "gpu.json").read_text())
    assert not summary["all_steps_ok"]
    assert summary["wall_s"] == 290
    assert summary["medium"] is None and summary["train_speed"] is None


def test_medium_picks_the_best_fixed_view(tmp_path):
    def row(views, rate):
        return {"views": views, "success_rate": rate, "ci95": [0, 1], "view_counts": {"overall": {}}}

    (tmp_path / "repro_box_in_bin.json").write_text(
        json.dumps(
            {
                "task": "box_in_bin",
                "rows": {
                    "mae_diffusion_top": row(["top"], 0.2),
                    "mae_diffusion_left": row(["left"], 0.5),
                    "mae_select": row("select", 0.4),
                },
            }
        )
    )
    m = gpu_run.medium(tmp_path)
    assert m["best_fixed_view"]["row"] == "mae_diffusion_left"
    assert m["mae_select_minus_best_fixed"] == pytest.approx(-0.1)


def test_reproduce_names_a_missing_size_file(tmp_path, capsys):
    with pytest.raises(SystemExit):
        reproduce.main(["--task", "box_in_bin", "--size", str(tmp_path / "nope.yaml")])
    assert "--size" in capsys.readouterr().err


def test_perf_targets_divide_two_entries_of_one_run():
    rows = [
        {"method": "mae_diffusion", "size": "cpu", "train_samples_per_s": 300.0},  # both cameras: not used
        {"method": "mae_diffusion_top", "size": "cpu", "train_samples_per_s": 100.0},
        {"method": "mae_select", "size": "cpu", "train_samples_per_s": 40.0},
        {"method": "mae_select", "size": "paper", "train_samples_per_s": 1.0},
    ]
    t = perf.targets(rows)["mae_select_cost_over_mae_diffusion"]
    assert t["ratio"] == 2.5 and t["bound"] == 2.2 and not t["met"]
    # The JSON says what each side looks at: one camera a chunk against one fixed camera.
    assert "one camera" in t["views"]["numerator"] and "one fixed camera (top)" in t["views"]["denominator"]
    row = perf.with_chunk_budget({"chunk_size": 20, "latency_ms_median": 100.0})
    assert row["chunk_duration_ms"] == 400.0 and row["latency_over_chunk_duration"] == 0.25


def test_perf_mae_diffusion_denominator_is_a_one_camera_policy():
    """The 2.2x target's MAE-Diffusion entry, built through the real Lightning CLI as perf builds it,
    is a policy of one fixed camera (its config's default would be both)."""
    entry = {e.key: e for e in perf.ENTRIES}["mae_diffusion_top"]
    model, _ = policy_speed.build(entry.config, True, entry.args)
    assert list(model.views) == ["top"] and not model.selecting
    both, _ = policy_speed.build("mae_diffusion", True)
    assert list(both.views) == ["top", "left"]


def test_gpu_speed_args_time_a_fit_through_the_one_builder(tmp_path):
    """gpu_run's speed fit: the experiment config and the size's overlays through bench/fit.py, then
    the timing fit's trainer options and the device's, parsed by the real Lightning CLI."""
    from argparse import Namespace

    a = Namespace(device="cpu", workers=0, precision="32-true", warmup=1, steps=2)
    args = gpu_run.speed_args(cpu_rows.BY_KEY["dp"], "tiny", tmp_path / "data", tmp_path / "w", a)
    configs = [args[i + 1] for i, x in enumerate(args) if x == "--config"]
    assert configs == [str(ROOT / "configs" / "box_in_bin_dp.yaml"), str(ROOT / "configs" / "cpu.yaml")]
    assert "--trainer.limit_train_batches=4" in args and "--trainer.logger=false" in args
    assert args[-1] == "--trainer.precision=32-true"  # the method's own overrides come after it: none for dp


def test_speed_entries_take_turns_so_their_ratios_share_the_load(monkeypatch):
    """measure_side_by_side runs one step of each entry per round (real models, real steps), so a
    load change during the run falls on every entry; its rows carry each entry's own figures."""
    order = []
    step = policy_speed._train_step

    def recorded(b, device):
        order.append(b.label)
        return step(b, device)

    monkeypatch.setattr(policy_speed, "_train_step", recorded)
    small = ("--data.init_args.chunk_size=4",)
    rows = policy_speed.measure_side_by_side(
        [("mae_diffusion", small, "a"), ("mae_select", small, "b")], True, 2, 2, 1, torch.device("cpu")
    )
    assert order == ["a", "b"] * 3  # a warm-up round, then two counted rounds
    assert [r["method"] for r in rows] == ["a", "b"] and all(r["train_samples_per_s"] > 0 for r in rows)
    assert rows[0]["chunk_size"] == 4 and rows[1]["latency_ms_median"] > 0
    tables = perf.tables_overrides("dp")
    assert "--data.init_args.chunk_size=20" in tables
    assert "--model.init_args.decoder.init_args.prediction_type=sample" in tables
    assert any(a.startswith("--model.init_args.resnet={") and "spatial: tokens" in a for a in tables)
    t = perf.targets([{**r, "size": "tables"} for r in rows], "tables")
    assert t == {}  # no entry of TARGETS is named a or b
