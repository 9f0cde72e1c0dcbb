"""bench/rows.py: the tables' rows as data. The plan read from bench/rows/*.yaml must be the plan the
code before it built (frozen in tests/bench/data/plan_before_rows_yaml.json by that code), row for
row: same keys, fields and settings digests, so that no stored result goes stale."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from bench import provenance, reproduce, rows

FROZEN = Path(__file__).parent / "data" / "plan_before_rows_yaml.json"


def row_digest(r: rows.Row) -> str:
    rec = {k: (list(v) if isinstance(v, tuple) else v) for k, v in r.__dict__.items()}
    return hashlib.sha256(json.dumps(rec, sort_keys=True).encode()).hexdigest()[:12]


def test_the_plan_from_yaml_is_the_plan_the_code_built_for_every_table_and_task():
    frozen = json.loads(FROZEN.read_text())
    assert rows.TABLES == (
        "table1", "table2", "table3", "anticollapse", "anticollapse_act", "selection", "fast", "seeds"
    )  # fmt: skip
    checked = 0
    for name, want in frozen.items():
        task, cams, tables = name.split("|")
        cams = cams.split(",") if cams else None
        p = rows.plan(task, tables.split(","), cams)
        assert p.cameras == want["cameras"], name
        if "," in tables:  # every table at once: the order and the rows two tables share
            assert [r.key for r in p.rows] == want["rows"], name
            continue
        s = reproduce.size(task)
        s = {**s, "cameras": cams} if cams else s
        got = [[r.key, row_digest(r), provenance.row_settings(r.method, r.views, s, r.args)] for r in p.rows]
        assert got == want["rows"], name
        checked += len(got)
    assert checked > 1000  # every task (9), both camera pairs where the task has them, every table


def write(tmp_path: Path, monkeypatch, text: str, name: str = "toy") -> None:
    (tmp_path / "groups.yaml").write_text("act: [--config, configs/decoders/act.yaml]\n")
    (tmp_path / f"{name}.yaml").write_text(text)
    monkeypatch.setattr(rows, "ROWS", tmp_path)


def test_a_row_template_expands_over_cameras_groups_and_twins(tmp_path, monkeypatch):
    write(
        tmp_path,
        monkeypatch,
        """
rows:
  - {each: {camera: cameras}, key: "a_{camera}", method: act, label: "A on {camera}", views: ["{camera}"],
     column: "{camera}", args: ["@act", "--x={camera}"]}
  - {key: s, method: mae_select, label: S, views: select, column: select, evals: all}
""",
    )
    (tmp_path / "twins.yaml").write_text(
        'twins_from: [toy]\nrows:\n  - {each: {n: [1, 2], t: ["a_{camera}", s]}, twin: "{t}", key: "{t}_{n}",'
        ' label: "{label} #{n}", args: ["@args", "--seed_everything={n}"]}\n'
    )
    p = rows.plan("pick_up_cup", ["toy"])
    assert [r.key for r in p.rows] == ["a_front", "a_wrist", "s"]
    a = p.rows[1]
    assert a.views == ("wrist",) and a.column == "wrist" and a.label == "A on wrist"
    assert a.args == ("--config", "configs/decoders/act.yaml", "--x=wrist")
    assert p.rows[2].views is None and p.rows[2].evals == ("front", "wrist")
    twins = rows.plan("pick_up_cup", ["twins"]).rows
    assert [r.key for r in twins] == ["a_front_1", "a_wrist_1", "s_1", "a_front_2", "a_wrist_2", "s_2"]
    assert twins[4].args == (*a.args, "--seed_everything=2") and twins[4].label == "A on wrist #2"
    assert twins[4].table == "twins" and twins[5].evals == ("front", "wrist")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("rows:\n  - {key: x, method: dp, label: X, views: [top], colour: red}\n", r"row 1 \(x\).*colour"),
        ("rows:\n  - {key: x, method: dp, label: X, views: [nope]}\n", r"row 1 \(x\): views \['nope'\]"),
        ("rows:\n  - {key: x, method: dp, label: X, views: all, args: ['@nope']}\n", r"no argument group"),
        ("rows:\n  - {key: x, method: dp, views: all}\n", r"row 1 \(x\): missing field\(s\) \['label'\]"),
        ("rows:\n  - {twin: y, key: x}\n", r"twin 'y' is no row of"),
        ("rows:\n  - {key: x, method: dp, label: X, views: all, each: [1]}\n", r"'each' must map"),
    ],
)
def test_a_bad_row_names_its_file_and_row(tmp_path, monkeypatch, text, match):
    write(tmp_path, monkeypatch, text)
    with pytest.raises(SystemExit, match=match):
        rows.plan("pick_up_cup", ["toy"])


def test_an_unknown_table_lists_the_tables():
    with pytest.raises(SystemExit, match=r"unknown table 'nope'; choose from table1, table2, table3, "):
        rows.plan("pick_up_cup", ["nope"])
    with pytest.raises(SystemExit, match=r"unknown table 'groups'"):
        rows.plan("pick_up_cup", ["groups"])
