"""bench/plateau.py judges each stored row's validation curve: three epochs within 5%, and when."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from bench import plateau


def _metrics(path: Path, per_epoch: list[dict[str, float]]) -> None:
    path.parent.mkdir(parents=True)
    keys = sorted({k for e in per_epoch for k in e})
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, ["epoch", "step", "train/loss", *keys])
        w.writeheader()
        for epoch, vals in enumerate(per_epoch):
            w.writerow({"epoch": epoch, "step": 10 * epoch + 9, "train/loss": 1.0})  # a train-only line
            w.writerow({"epoch": epoch, "step": 10 * epoch + 9, **vals})


def test_first_epoch_ending_three_within_the_band():
    assert plateau.plateau_epoch([1.0, 0.5, 0.3, 0.29, 0.295, 0.2], 0.05) == 4
    assert plateau.plateau_epoch([1.0, 0.5, 0.3, 0.2], 0.05) is None


def test_rows_report_minutes_to_plateau_and_the_selecting_rows_metric(tmp_path):
    work, results = tmp_path / "repro", tmp_path / "results"
    runs = work / "toy" / "runs"
    _metrics(runs / "dp_left" / "version_0" / "metrics.csv",
             [{"val/loss": v} for v in (0.5, 0.2, 0.1, 0.1, 0.102, 0.101)])
    # A selecting row: val/loss jumps with the selector's cross-entropy; its action terms flatten.
    _metrics(runs / "mae_select" / "version_0" / "metrics.csv",
             [{"val/loss": a + n + (0.6 if i >= 2 else 0), "val/action": a, "val/next_action": n}
              for i, (a, n) in enumerate([(0.3, 0.3), (0.2, 0.2), (0.1, 0.1), (0.1, 0.1), (0.1, 0.1)])])
    _metrics(runs / "short" / "version_0" / "metrics.csv", [{"val/loss": 1.0}, {"val/loss": 0.5}])
    results.mkdir()
    (results / "repro_toy.json").write_text(json.dumps({"rows": {
        "dp_left": {"train_wall_s": 600.0}, "mae_select": {"train_wall_s": 3000.0}, "short": {}}}))
    out = tmp_path / "plateau.json"
    argv = ["--work", str(work), "--results", str(results), "--out", str(out), "--minutes", "9"]
    assert plateau.main(argv) == 0
    rows = {r["row"]: r for r in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"dp_left", "mae_select"}  # fewer than three epochs: nothing to judge
    dp = rows["dp_left"]
    assert dp["plateaued"] and dp["plateau_epoch"] == 4 and dp["minutes_to_plateau"] == 8.3
    assert dp["meets_target"]
    sel = rows["mae_select"]
    assert sel["metric"] == "val/action + val/next_action" and sel["plateau_epoch"] == 4
    assert sel["minutes_to_plateau"] == 50.0 and not sel["meets_target"]


def test_action_l1_metric_judges_the_sampled_chunk_error(tmp_path):
    """--metric action_l1: a row whose val/loss jumps about but whose chunk error has flattened."""
    work, results = tmp_path / "repro", tmp_path / "results"
    noisy = (0.5, 0.2, 0.4, 0.1, 0.3)
    l1 = (0.05, 0.03, 0.02, 0.0201, 0.0202)
    _metrics(work / "toy" / "runs" / "dp_left" / "version_0" / "metrics.csv",
             [{"val/loss": a, "val/action_l1": b} for a, b in zip(noisy, l1, strict=True)])
    results.mkdir()
    (results / "repro_toy.json").write_text(json.dumps({"rows": {"dp_left": {"train_wall_s": 500.0}}}))
    base = ["--work", str(work), "--results", str(results)]
    assert plateau.main(base) == 0
    by_loss = json.loads((results / "plateau.json").read_text())["rows"][0]
    assert not by_loss["plateaued"] and by_loss["metric"] == "val/loss"
    assert plateau.main([*base, "--metric", "action_l1"]) == 0
    doc = json.loads((results / "plateau_action_l1.json").read_text())
    row = doc["rows"][0]
    assert doc["metric"] == "action_l1" and row["metric"] == "val/action_l1"
    assert row["plateaued"] and row["plateau_epoch"] == 4 and row["minutes_to_plateau"] == 8.3


def test_a_size_with_its_own_folder_is_judged_on_the_runs_there(tmp_path):
    """A results file of a size with a ``subdir`` (bench/repro_cpu_16ep.yaml) is judged on
    repro/<task>/<subdir>/runs, not on the equal-epoch runs of the same rows beside it."""
    work, results = tmp_path / "repro", tmp_path / "epochs16"
    _metrics(work / "toy" / "runs" / "dp_left" / "version_0" / "metrics.csv",
             [{"val/loss": v} for v in (0.5, 0.2, 0.1)])  # the equal-epoch run: not flat
    _metrics(work / "toy" / "epochs16" / "runs" / "dp_left" / "version_0" / "metrics.csv",
             [{"val/loss": v} for v in (0.5, 0.2, 0.1, 0.1, 0.101)])
    results.mkdir()
    (results / "repro_toy.json").write_text(json.dumps({
        "size": {"subdir": "epochs16"}, "rows": {"dp_left": {"train_wall_s": 500.0, "epochs": 5}}}))
    assert plateau.main(["--work", str(work), "--results", str(results), "--tasks", "toy"]) == 0
    row = json.loads((results / "plateau.json").read_text())["rows"][0]
    assert row["epochs"] == 5 and row["plateaued"] and row["plateau_epoch"] == 4


def test_a_size_with_its_own_cameras_is_judged_on_that_pairs_runs(tmp_path):
    """A size with ``cameras`` (bench/repro_cpu_16ep_top_wrist.yaml) ran in repro/<task>_<cams>/;
    unasked, that folder is not taken for a task of its own."""
    work, results = tmp_path / "repro", tmp_path / "top_wrist"
    _metrics(work / "toy" / "epochs16" / "runs" / "dp_wrist" / "version_0" / "metrics.csv",
             [{"val/loss": v} for v in (0.5, 0.2, 0.1)])  # the task's own pair: another run
    _metrics(work / "toy_top_wrist" / "epochs16" / "runs" / "dp_wrist" / "version_0" / "metrics.csv",
             [{"val/loss": v} for v in (0.5, 0.2, 0.1, 0.1, 0.101)])
    results.mkdir()
    (results / "repro_toy.json").write_text(json.dumps({
        "size": {"subdir": "epochs16", "cameras": ["top", "wrist"]},
        "rows": {"dp_wrist": {"train_wall_s": 500.0, "epochs": 5}}}))
    assert plateau.main(["--work", str(work), "--results", str(results)]) == 0
    rows = json.loads((results / "plateau.json").read_text())["rows"]
    assert [r["task"] for r in rows] == ["toy"]
    assert rows[0]["epochs"] == 5 and rows[0]["plateaued"] and rows[0]["plateau_epoch"] == 4


def test_perf_copies_the_plateau_target_from_plateau_json(tmp_path):
    """bench/perf.py --copy-only puts plateau.py's verdict into perf.json beside the speed targets,
    and the README's table prints it with the epoch counted from 1; a missing --out is refused."""
    from bench import perf, report

    work, results = tmp_path / "repro", tmp_path / "results"
    _metrics(work / "toy" / "runs" / "dp_left" / "version_0" / "metrics.csv",
             [{"val/loss": v} for v in (0.5, 0.2, 0.1, 0.1, 0.102, 0.101)])
    results.mkdir()
    (results / "repro_toy.json").write_text(json.dumps({"rows": {"dp_left": {"train_wall_s": 600.0}}}))
    judged = tmp_path / "plateau.json"
    assert plateau.main(["--work", str(work), "--results", str(results), "--out", str(judged)]) == 0
    out = tmp_path / "perf.json"
    kept = {"x": {"what": "a measured ratio", "ratio": 1.9, "bound": 2.2, "met": True}}
    out.write_text(json.dumps({"command": "python bench/perf.py", "targets": kept}))
    assert perf.main(["--copy-only", "--out", str(out), "--plateau", str(judged)]) == 0
    doc = json.loads(out.read_text())
    assert doc["targets"] == kept  # nothing measured is touched
    row = doc["plateau"]["rows"][0]
    assert row["row"] == "dp_left" and row["minutes_to_plateau"] == 8.3 and row["met"]
    assert str(judged) in doc["plateau"]["source"]
    line = next(x for x in report.perf({**doc, **_perf_minimum()}) if "validation plateau" in x)
    assert "epoch 5 of 6" in line and "| 8.3 | <= 60 |" in line
    try:
        perf.main(["--copy-only", "--out", str(tmp_path / "missing.json")])
    except SystemExit as e:
        assert "needs an existing --out file" in str(e)
    else:
        raise AssertionError("--copy-only without an --out file must be refused")


def _perf_minimum() -> dict:
    """The measured sections report.perf reads, at their smallest."""
    return {
        "evaluation": {"per_episode_s": {"physics_s": 1, "rendering_s": 1, "policy_s": 1}},
        "loader": {"loader_samples_per_s": 1, "mae_select_train_samples_per_s": 1, "ratio": 1, "target": 4},
        "rendering": {
            "saving_fraction": 0.5,
            "selected_only_s_per_episode": 1,
            "all_candidates_s_per_episode": 2,
        },
    }
