"""Training seeds (issue 45.3) and the fixed camera chosen on validation seeds (issue 45.4), on the
results records bench/reproduce.py writes: per-seed runs pooled with maeselect.eval.stats.pool, old
rows migrated to the seed they trained with, and MAE-Select compared with the chosen camera on the
test seeds only. Real pooling and bootstrap, no training."""

from __future__ import annotations

import pytest

from bench import benchmarks, reproduce
from maeselect.eval.stats import wilson

SIZE = {"policy": {}, "eval": {"episodes": 4, "seed": 100000}, "episodes": 2}


def run(key: str, seed: int, outcomes: list[bool], views="select", val: list[bool] | None = None) -> dict:
    """One seed's record as run_row writes it (the fields merging reads)."""
    settings = reproduce.row_settings("dp" if views != "select" else "mae_select", views, SIZE)
    k, n = sum(outcomes), len(outcomes)
    rec = {
        "table": "table1", "label": key, "column": "c", "views": views, "extra_args": [],
        "method": "dp" if views != "select" else "mae_select", "settings": settings, "data_sha256": "d",
        "seed": seed, "successes": k, "n_episodes": n, "success_rate": k / n, "ci95": list(wilson(k, n)),
        "outcomes": outcomes, "stage_fractions": {"reached": 1.0, "placed": k / n}, "command": f"c{seed}",
    }  # fmt: skip
    if val is not None:
        kv = sum(val)
        rec["validation"] = {
            "successes": kv, "n_episodes": len(val), "success_rate": kv / len(val),
            "ci95": list(wilson(kv, len(val))), "stage_fractions": {"reached": 1.0, "placed": 0.0},
            "outcomes": val, "eval_seeds": [200000, 200000 + len(val) - 1],
        }  # fmt: skip
    return rec


def test_seeds_pool_and_a_seed_resumes_without_the_others():
    one = reproduce.merge_seed(None, run("m", 0, [True, False, False, False]))
    assert one["train_seeds"] == [0] and one["successes"] == 1 and "seed_runs" not in one
    assert one["per_seed"] == [
        {"seed": 0, "successes": 1, "n_episodes": 4, "outcomes": [True, False, False, False]}
    ]
    two = reproduce.merge_seed(one, run("m", 2, [True, True, True, False]))
    assert two["train_seeds"] == [0, 2] and (two["successes"], two["n_episodes"]) == (4, 8)
    assert two["ci95"] == list(wilson(4, 8)) and two["command"] == "c0"  # the lowest seed's run
    assert two["stage_fractions"]["placed"] == pytest.approx(0.5)
    three = reproduce.merge_seed(two, run("m", 1, [False] * 4))
    assert three["train_seeds"] == [0, 1, 2] and three["successes"] == 4 and three["n_episodes"] == 12
    again = reproduce.merge_seed(three, run("m", 1, [True] * 4))  # seed 1 run again replaces itself
    assert again["train_seeds"] == [0, 1, 2] and again["successes"] == 8
    other = run("m", 3, [True] * 4)
    other["settings"] = "changed"  # other settings: the old seeds are not pooled with it
    assert reproduce.merge_seed(again, other)["train_seeds"] == [3]


def test_rows_trained_once_migrate_to_the_seed_they_trained_with():
    results = {"rows": {
        "a": {"successes": 3, "n_episodes": 50, "extra_args": [], "command": "python cli.py fit"},
        "a_seed2": {"successes": 1, "n_episodes": 50, "extra_args": ["--seed_everything=2"], "command": ""},
    }}  # fmt: skip
    assert reproduce.give_rows_seeds(results) and not reproduce.give_rows_seeds(results)
    assert results["rows"]["a"]["per_seed"] == [
        {"seed": 0, "successes": 3, "n_episodes": 50, "outcomes": None}
    ]
    assert results["rows"]["a_seed2"]["train_seeds"] == [2]
    assert results["rows"]["a"]["successes"] == 3  # the measured figures stay as they were


def test_the_fixed_camera_is_chosen_on_validation_and_compared_on_test_seeds():
    rows = {
        # dp_a is better on the test seeds, dp_b on the validation seeds: the validation seeds choose.
        "dp_a": run("dp_a", 0, [True] * 4, views=["a"], val=[True, False, False, False]),
        "dp_b": run("dp_b", 0, [False, False, True, False], views=["b"], val=[True, True, False, False]),
        "sel": run("sel", 0, [True, True, False, False]),
    }
    results = {"size": SIZE, "rows": {k: reproduce.merge_seed(None, r) for k, r in rows.items()}}
    assert reproduce.mark_chosen_on_validation(results) == {"dp_a", "dp_b"}
    assert (
        results["rows"]["dp_b"]["chosen_on_validation"]
        and not results["rows"]["dp_a"]["chosen_on_validation"]
    )
    cmp = results["compare"]["sel"]
    assert cmp["against"] == "dp_b" and cmp["diff"] == pytest.approx(0.25)  # 2/4 - 1/4 on the test seeds
    lo, hi = cmp["ci95"]
    assert lo <= 0.25 <= hi
    md = benchmarks.chosen_md({(".", "t"): results})
    assert "| . | t | `dp_b` (2/4) | `sel` |" in md[4] and "+25%" in md[4]
    # Without per-episode outcomes there is nothing to pair: no difference is made up.
    results["rows"]["sel"]["per_seed"][0]["outcomes"] = None
    reproduce.mark_chosen_on_validation(results)
    assert results["compare"]["sel"]["diff"] is None


def test_validation_seeds_must_not_be_test_seeds():
    assert reproduce.validation_seeds({"eval": {"episodes": 50, "seed": 100000}}) is None
    ok = {"eval": {"episodes": 50, "seed": 100000, "validation_seed": 200000}}
    assert reproduce.validation_seeds(ok) == (200000, 50)
    with pytest.raises(SystemExit, match="validation_seed 100040 .* overlaps the test seeds 100000-100049"):
        reproduce.validation_seeds({"eval": {"episodes": 50, "seed": 100000, "validation_seed": 100040}})
    with pytest.raises(SystemExit, match="--train-seeds '0,0'"):
        reproduce.train_seeds("0,0")


def test_a_standing_figure_comes_from_a_current_row_or_the_page_is_not_written():
    d = {"size": SIZE, "rows": {"sel": reproduce.merge_seed(None, run("sel", 0, [True, True, False, False]))}}
    found = {(".", "t"): d}
    assert (
        benchmarks.fill_standing("places {{.:t:sel}}.", found)
        == f"places 2/4 [{wilson(2, 4)[0]:.0%}, {wilson(2, 4)[1]:.0%}]."
    )
    with pytest.raises(SystemExit, match=r"\{\{.:t:gone\}\} names no current row"):
        benchmarks.fill_standing("{{.:t:gone}}", found)
