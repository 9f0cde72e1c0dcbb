"""The rows of the reproduction's tables, read from ``bench/rows/<table>.yaml``.

A table file lists rows as data (key, method, label, views, args, column, evals; see
``bench/rows/table1.yaml``), the way paper configs are generated from templates: ``each`` repeats a
row over values (``cameras``: the task's cameras; a ``{camera}`` value inside a list repeats for
every camera in place), ``{name}`` fills them in, ``@name`` in args stands for a list of
``bench/rows/groups.yaml``, and ``twin: <key>`` starts a row from a row of the tables named in
``twins_from`` (``{label}`` is then the twin's label, ``@args`` its arguments). :func:`plan` loads and
expands them; nothing here trains or reads results.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from bench.paths import ROOT

ROWS = ROOT / "bench" / "rows"
GROUPS = "groups"  # bench/rows/groups.yaml: argument lists, not a table
FIELDS = ("key", "table", "method", "label", "views", "args", "column", "evals", "each", "twin")


@dataclass(frozen=True)
class Row:
    """One trained-and-evaluated configuration: a cell of a paper table."""

    key: str
    """Unique within a task (``dp_top``); the run's folder name."""
    table: str
    method: str
    """The config suffix: ``configs/<task>_<method>.yaml``."""
    label: str
    """The table's row label (``Diffusion Policy``)."""
    views: tuple[str, ...] | None
    """Fixed cameras (train and test); None: MAE-Select's choice among all of the task's cameras."""
    args: tuple[str, ...] = ()
    """Extra ``cli.py fit`` arguments of this row (a decoder config, an anti-collapse option)."""
    column: str = ""
    """The table column (``top``, ``both``, ``select``)."""
    evals: tuple[str, ...] = ()
    """Cameras to force, one evaluation each, instead of the policy's own choice (a view-agnostic
    policy, whose selector never trained); the first is the row's headline result."""


@dataclass
class Plan:
    task: str
    cameras: list[str]
    rows: list[Row] = field(default_factory=list)


class RowError(SystemExit):
    """A table file that does not describe rows: the message names the file and the row."""


def _yaml(path: Path) -> dict:
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise RowError(f"rows: {path}: expected a mapping at the top, got {type(data).__name__}")
    return data


def tables() -> tuple[str, ...]:
    """The tables there are files for, in their ``order``."""
    files = {p.stem: _yaml(p) for p in ROWS.glob("*.yaml") if p.stem != GROUPS}
    return tuple(sorted(files, key=lambda t: (files[t].get("order", 99), t)))


def table_titles() -> dict[str, str]:
    """Each table's heading in BENCHMARKS.md, in table order."""
    return {t: _yaml(ROWS / f"{t}.yaml").get("title", t) for t in tables()}


def groups() -> dict[str, list[str]]:
    return {k: [str(a) for a in v] for k, v in _yaml(ROWS / f"{GROUPS}.yaml").items()}


TABLES = tables()
FAST = tuple(groups()["fast"])
"""The frozen-MV-MAE fast path (issue 19): contexts under no_grad, no L_MAE, each frame's context
computed once (so one fixed crop per frame)."""


def task_cameras(task: str) -> list[str]:
    """The policy cameras of ``task``, from its MAE-Select config (the two of Table 1)."""
    path = ROOT / "configs" / f"{task}_mae_select.yaml"
    if not path.exists():
        have = sorted(
            p.name[: -len("_mae_select.yaml")] for p in (ROOT / "configs").glob("*_mae_select.yaml")
        )
        raise SystemExit(f"reproduce: no config {path.name} for task {task!r}; tasks: {', '.join(have)}")
    return list(yaml.safe_load(path.read_text())["data"]["init_args"]["cameras"])


def _fill(value, names: dict[str, str]):
    """``value`` with every ``{name}`` of ``names`` filled in, through lists."""
    if isinstance(value, list):
        return [_fill(v, names) for v in value]
    if isinstance(value, str):
        for k, v in names.items():
            value = value.replace("{" + k + "}", v)
    return value


def _expansions(spec: dict, cams: list[str], where: str) -> list[dict[str, str]]:
    """The names of every copy of a row with ``each`` (one empty mapping without), first name outer."""
    each = spec.get("each") or {}
    if not isinstance(each, dict):
        raise RowError(f"rows: {where}: 'each' must map names to lists of values")
    lists = []
    for name, values in each.items():
        if values == "cameras":
            values = cams
        if not isinstance(values, list):
            raise RowError(f"rows: {where}: each.{name} must be a list or 'cameras', got {values!r}")
        # A value naming {camera} stands for one value per camera, in place.
        lists.append(
            [str(v).replace("{camera}", c) for v in values for c in (cams if "{camera}" in str(v) else ("",))]
        )
    return [dict(zip(each, combo, strict=True)) for combo in itertools.product(*lists)]


def _args(items, where: str, named: dict[str, list[str]], twin: Row | None) -> tuple[str, ...]:
    out: list[str] = []
    for a in items or ():
        a = str(a)
        if a == "@args":
            if twin is None:
                raise RowError(f"rows: {where}: '@args' stands for a twin's arguments; the row has no twin")
            out += twin.args
        elif a.startswith("@"):
            if a[1:] not in named:
                raise RowError(f"rows: {where}: no argument group {a!r}; groups: {', '.join(sorted(named))}")
            out += named[a[1:]]
        else:
            out.append(a)
    return tuple(out)


def _views(value, cams: list[str], where: str) -> tuple[str, ...] | None:
    if value == "select":
        return None
    if value == "all":
        return tuple(cams)
    if isinstance(value, list) and value and all(v in cams for v in value):
        return tuple(value)
    raise RowError(f"rows: {where}: views {value!r} must be 'select', 'all' or a list of the task's {cams}")


def table_rows(table: str, cams: list[str]) -> list[Row]:
    """The rows of ``bench/rows/<table>.yaml`` on cameras ``cams``, in file order."""
    path = ROWS / f"{table}.yaml"
    if table == GROUPS or not path.is_file():
        raise SystemExit(f"reproduce: unknown table {table!r}; choose from {', '.join(TABLES)}")
    spec = _yaml(path)
    named = groups()
    twins = {r.key: r for t in spec.get("twins_from", ()) for r in table_rows(t, cams)}
    out: list[Row] = []
    for i, raw in enumerate(spec.get("rows") or ()):
        name = raw.get("key", "?") if isinstance(raw, dict) else repr(raw)
        where = f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path} row {i + 1} ({name})"
        if not isinstance(raw, dict):
            raise RowError(f"rows: {where}: a row is a mapping of {', '.join(FIELDS)}")
        if unknown := sorted(set(raw) - set(FIELDS)):
            raise RowError(f"rows: {where}: unknown field(s) {unknown}; fields: {', '.join(FIELDS)}")
        for names in _expansions(raw, cams, where):
            r = {k: _fill(v, names) for k, v in raw.items() if k != "each"}
            twin = None
            if "twin" in r:
                if r["twin"] not in twins:
                    raise RowError(
                        f"rows: {where}: twin {r['twin']!r} is no row of {spec.get('twins_from')} on {cams}"
                    )
                twin = twins[r["twin"]]
                r = {**{k: _fill(v, {"label": twin.label}) for k, v in r.items()}, "twin": twin}
            missing = [k for k in ("key", "method", "label", "views") if k not in r and twin is None]
            if missing:
                raise RowError(f"rows: {where}: missing field(s) {missing}")
            evals = r.get("evals", list(twin.evals) if twin else [])
            out.append(
                Row(
                    key=str(r.get("key", twin.key if twin else "")),
                    table=str(r.get("table", table)),
                    method=str(r.get("method", twin.method if twin else "")),
                    label=str(r.get("label", twin.label if twin else "")),
                    views=_views(r["views"], cams, where) if "views" in r else twin.views,
                    args=_args(r["args"], where, named, twin) if "args" in r else (twin.args if twin else ()),
                    column=str(r.get("column", twin.column if twin else "")),
                    evals=tuple(cams) if evals == "all" else tuple(evals),
                )
            )
    return out


def plan(task: str, tables: list[str], cameras: list[str] | None = None) -> Plan:
    """The rows of ``tables`` for ``task``, on its Table 1 cameras or on ``cameras``; a row two tables
    share (Table 3's MAE-Diffusion rows are Table 1's) is planned once, where it first appears."""
    cams = list(cameras) if cameras else task_cameras(task)
    seen: dict[str, Row] = {}
    for table in tables:
        for r in table_rows(table, cams):
            seen.setdefault(r.key, r)
    return Plan(task, cams, list(seen.values()))


def uses_mae(row: Row) -> bool:
    return row.method.startswith("mae")


def decoder_of(method: str, args=()) -> str:
    """The action decoder a row trains: ``act`` (the ACT rows, or a row given
    ``configs/decoders/act.yaml``) or ``diffusion`` (every other config's)."""
    act = method in ("act", "mae_act") or "configs/decoders/act.yaml" in args
    return "act" if act else "diffusion"
