"""The suite's headroom summary: best fixed camera chosen on validation seeds, the per-episode oracle
over one-camera policies of one training seed, and the paired gap (bench/headroom.py)."""

from __future__ import annotations

import json

import pytest

from bench import headroom


def row(views, per_seed, validation=None, method="dp"):
    items = [
        {"seed": s, "successes": sum(o), "n_episodes": len(o), "outcomes": o} for s, o in per_seed.items()
    ]
    k, n = sum(i["successes"] for i in items), sum(i["n_episodes"] for i in items)
    r = {"method": method, "views": views, "successes": k, "n_episodes": n, "success_rate": k / n,
         "ci95": [0, 1], "train_seeds": list(per_seed), "per_seed": items}  # fmt: skip
    if validation is not None:
        r["validation"] = {"success_rate": validation}
    return r


def two_camera_rows():
    # left solves the first half of the episodes, right the second: each fixed camera 50%, oracle 100%.
    left = {0: [True, True, False, False], 1: [True, False, False, False]}
    right = {0: [False, False, True, True], 1: [False, True, True, True]}
    # right is better on the test seeds, left on the validation seeds: left must be the chosen one.
    return {"dp_left30": row(["left30"], left, validation=0.6), "dp_right30": row(["right30"], right, 0.4)}


def test_best_fixed_is_chosen_on_validation_and_oracle_takes_any_camera_per_episode():
    h, why = headroom.headroom(two_camera_rows())
    assert why is None
    assert h["best_fixed"]["row"] == "dp_left30"
    assert h["best_fixed"]["successes"] == 3 and h["best_fixed"]["n_episodes"] == 8
    assert h["oracle"]["successes"] == 8  # every episode is solved by one camera of its own seed
    assert h["gap"]["diff"] == pytest.approx(1 - 3 / 8)
    assert h["gap_met"] is True


def test_oracle_does_not_mix_training_seeds():
    rows = two_camera_rows()
    # seed 1's left fails where seed 0's left succeeded: the oracle of seed 1 must not borrow it.
    rows["dp_left30"] = row(["left30"], {0: [True, True, False, False], 1: [False, False, False, False]}, 0.6)
    rows["dp_right30"] = row(["right30"], {0: [False, False, True, True], 1: [False, False, True, True]}, 0.4)
    h, _ = headroom.headroom(rows)
    assert h["oracle"]["successes"] == 4 + 2


def test_unmeasurable_until_seeds_and_validation_agree():
    rows = two_camera_rows()
    rows["dp_right30"] = row(["right30"], {0: [False, False, True, True]}, 0.4)
    h, why = headroom.headroom(rows)
    assert h is None and "different training seeds" in why
    rows = two_camera_rows()
    del rows["dp_right30"]["validation"]
    h, why = headroom.headroom(rows)
    assert h is None and "dp_right30" in why


def test_summary_file_names_role_cameras_and_mae_select_difference(tmp_path):
    rows = two_camera_rows()
    chosen = {0: [True, True, True, False], 1: [True, True, False, True]}
    rows["mae_select_cf"] = row(None, chosen, method="mae_select")
    (tmp_path / "repro_peek_pick.json").write_text(json.dumps({"rows": rows}))
    assert headroom.main(["--tasks", "peek_pick", "--results", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "view_choice.json").read_text())["peek_pick"]
    assert s["role"] == "tuning" and s["cameras"] == ["left75", "left30", "right30", "right75"]
    assert s["best_mae_select"] == "mae_select_cf"
    assert s["diff_vs_best_fixed"]["diff"] == pytest.approx(6 / 8 - 3 / 8)
    assert {r["row"] for r in s["rows"]} == {"dp_left30", "dp_right30", "mae_select_cf"}


def test_unknown_task_names_the_suite():
    with pytest.raises(SystemExit, match="peek_pick"):
        headroom.main(["--tasks", "box_in_bin"])


def test_benchmarks_page_shows_the_headroom_table(tmp_path):
    from bench import benchmarks

    rows = two_camera_rows()
    (tmp_path / "repro_peek_pick.json").write_text(json.dumps({"rows": rows}))
    headroom.main(["--tasks", "peek_pick", "--results", str(tmp_path)])
    lines = benchmarks.suite_md([{"task": "peek_pick", "rows": {}, "size": {}, "cameras": []}], tmp_path)
    (row,) = [line for line in lines if line.startswith("| `peek_pick`")]
    assert "| tuning | 4 | 0, 1 | `dp_left30` 38% " in row and "(3/8)" in row and "(8/8)" in row
    assert "+62 [" in row and row.endswith("| not run |")
    assert benchmarks.suite_md([], tmp_path) == []  # no suite results: no section



def test_per_stage_headroom_shows_where_it_is_made_and_lost():
    rows = two_camera_rows()
    # Stages 0-2 (reached, lifted); each camera lifts on its own half, each reaches everywhere.
    for key, lifted in (("dp_left30", (0, 1)), ("dp_right30", (2, 3))):
        for item in rows[key]["per_seed"]:
            item["stages"] = [2 if j in lifted else 1 for j in range(4)]
        rows[key]["stage_fractions"] = {"reached": 1.0, "lifted": 0.5}
    h, _ = headroom.headroom(rows)
    assert h["per_stage"]["reached"] == {"best_fixed": 1.0, "oracle": 1.0}
    assert h["per_stage"]["lifted"] == {"best_fixed": 0.5, "oracle": 1.0}
    del rows["dp_right30"]["per_seed"][1]["stages"]  # one seed without stages: not measured
    assert "per_stage" not in headroom.headroom(rows)[0]


def test_rows_of_other_settings_are_left_out(tmp_path):
    from bench.provenance import row_settings

    size = {"policy": {"trainer": {"max_epochs": 10}}, "eval": {"episodes": 4}, "episodes": 2, "resnet": {}}
    rows = two_camera_rows()
    for r in rows.values():
        r.update(extra_args=[], epochs=10, settings=row_settings("dp", r["views"], size, (), 10))
    rows["dp_right30"]["settings"] = "0" * 12  # trained with another size: not comparable
    (tmp_path / "repro_peek_pick.json").write_text(json.dumps({"rows": rows, "size": size}))
    headroom.main(["--tasks", "peek_pick", "--results", str(tmp_path)])
    s = json.loads((tmp_path / "view_choice.json").read_text())["peek_pick"]
    assert [r["row"] for r in s["rows"]] == ["dp_left30"]
    assert s["headroom"] is None and "1 one-camera" in s["headroom_missing"]
