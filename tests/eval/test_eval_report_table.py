"""Wilson intervals, stage fractions, view counts and the Markdown results table."""

from __future__ import annotations

import json

import pytest

from maeselect.eval import table
from maeselect.eval.report import format_rate, stage_fractions, view_counts, wilson_interval


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        # 81/263 is Newcombe (1998)'s worked example (Wilson 0.2553-0.3662); the others worked by hand
        # at z = 1.96, e.g. 26/50: centre 0.5584, half-width 0.1437, denominator 1.0768.
        (5, 10, 0.2366, 0.7634),
        (0, 10, 0.0, 0.2775),
        (10, 10, 0.7225, 1.0),
        (26, 50, 0.3851, 0.6520),
        (81, 263, 0.2553, 0.3662),
    ],
)
def test_wilson_interval_known_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-4)


def test_wilson_interval_edges():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(0, 50)[0] == 0.0 and wilson_interval(50, 50)[1] == 1.0
    with pytest.raises(ValueError, match="successes <= n"):
        wilson_interval(6, 5)


def test_stage_fractions_and_view_counts():
    assert stage_fractions([0, 1, 4, 2, 4], ("touched", "lifted", "in", "inserted")) == {
        "touched": 0.8,
        "lifted": 0.6,
        "in": 0.4,
        "inserted": 0.4,
    }
    counts = view_counts([[["top"], ["left"]], [["left"], ["left"], ["top"]]], ["top", "left"])
    assert counts["overall"] == {"top": 2, "left": 3}
    assert counts["per_chunk"] == [{"top": 1, "left": 1}, {"top": 0, "left": 2}, {"top": 1, "left": 0}]
    assert "per_stage" not in counts  # records written before chunk_stages existed
    staged = view_counts(
        [[["top"], ["left"]], [["left"], ["left"], ["top"]]],
        ["top", "left"],
        [[0, 2], [0, 1, 1]],
        ("reached", "grasped"),
    )
    assert staged["per_stage"] == {
        "start": {"top": 1, "left": 1},
        "reached": {"top": 1, "left": 1},
        "grasped": {"top": 0, "left": 1},
    }


def write_report(path, task, method, views, mode, k, n, cameras):
    lo, hi = wilson_interval(k, n)
    path.mkdir(parents=True)
    (path / "eval.json").write_text(
        json.dumps(
            {
                "task": task,
                "method": method,
                "views": views,
                "views_mode": mode,
                "cameras": cameras,
                "n_episodes": n,
                "successes": k,
                "success_rate": k / n,
                "ci95": [lo, hi],
                "complete": True,
            }
        )
    )


def test_table_has_the_shape_of_table_1(tmp_path, capsys):
    cams = ["top", "front"]
    runs = [
        ("dp_top", "insertion", "resnet/diffusion/top", ["top"], "fixed", 21, 50),
        ("dp_front", "insertion", "resnet/diffusion/front", ["front"], "fixed", 22, 50),
        ("dp_both", "insertion", "resnet/diffusion/top+front", ["top", "front"], "fixed", 25, 50),
        ("maed_top", "insertion", "mae/diffusion/top", ["top"], "fixed", 24, 50),
        ("sel", "insertion", "mae/diffusion/select", "select", "select", 26, 50),
        ("sel_top", "insertion", "mae/diffusion/select", ["top"], "forced", 20, 50),
        ("box_sel", "box_in_bin", "mae/diffusion/select", "select", "select", 44, 50),
    ]
    for name, task, method, views, mode, k, n in runs:
        write_report(
            tmp_path / name, task, method, views, mode, k, n, cams if task == "insertion" else ["top", "left"]
        )
    assert table.main([str(tmp_path), "--out", str(tmp_path / "t.md")]) == 0
    text = capsys.readouterr().out
    assert (tmp_path / "t.md").read_text() == text
    lines = text.splitlines()
    assert lines[0] == (
        "| Method | insertion: top | insertion: front | insertion: top+front | box_in_bin: select |"
    )
    assert lines[1] == "|---|:---:|:---:|:---:|:---:|"
    assert lines[2] == "| Diffusion Policy | 42% [29, 56] | 44% [31, 58] | 50% [37, 63] | – |"
    assert lines[3] == "| MAE-Diffusion | 48% [35, 61] | – | – | – |"
    assert lines[4] == "| MAE-Select (fixed view) | 40% [28, 54] | – | – | – |"
    # MAE-Select spans its task's columns: one result, best of the task in bold.
    assert lines[5] == "| MAE-Select | **52% [39, 65]** |  |  | **88% [76, 94]** |"
    assert "50 episodes per training" in text
    # Hand-written reports without train_seed: each is one training of unknown seed, and it says so.
    assert "7 report(s) record no training seed" in text
    assert format_rate({"success_rate": 0.52, "ci95": wilson_interval(26, 50)}) == "52% [39, 65]"


def test_table_refuses_conflicts_and_junk(tmp_path, capsys):
    write_report(tmp_path / "a", "insertion", "resnet/diffusion/top", ["top"], "fixed", 1, 2, ["top"])
    write_report(tmp_path / "b", "insertion", "resnet/diffusion/top", ["top"], "fixed", 2, 2, ["top"])
    assert table.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 2
    assert "two results for Diffusion Policy / insertion / top, neither records its training seed" in (
        capsys.readouterr().err
    )
    (tmp_path / "junk.json").write_text("{}")
    assert table.main([str(tmp_path / "junk.json")]) == 2
    assert "not an eval.json" in capsys.readouterr().err
    assert table.main([str(tmp_path / "missing")]) == 2
