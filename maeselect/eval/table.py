"""``python cli.py table RUN_DIR...``: eval.json files as a Markdown table shaped like the paper's Table 1.

Rows are methods, columns are task x views: a fixed-view method (Diffusion Policy, MAE-Diffusion,
ACT, ...) fills one column per camera set it was evaluated with; MAE-Select, which chooses a view
every chunk, gives one result that spans its task's columns (Markdown has no merged cells: the
result sits in the task's first column and the rest of the span is left empty; ``–`` marks a
combination that was not evaluated). MAE-Select evaluated with one camera forced (``--views top``)
is a fixed-view row of its own. Cells read ``52% [38, 65]``: success rate and Wilson 95% interval;
the best rate of each task is bold.

Each RUN_DIR is an eval.json, a folder holding one, or a folder whose subfolders hold them.

    python cli.py table eval/insertion_* eval/box_in_bin_* --out results.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from maeselect.eval.report import atomic_write_text, format_rate, view_label
from maeselect.sim import registry

FAMILIES = {
    "resnet/diffusion": "Diffusion Policy",
    "mae/diffusion": "MAE-Diffusion",
    "mae_encoder/diffusion": "MAE-Encoder",
    "resnet/act": "ACT",
    "mae/act": "MAE-ACT",
    "mae_encoder/act": "MAE-Encoder (ACT)",
}
ROW_ORDER = [
    "Diffusion Policy",
    "MAE-Encoder",
    "MAE-Diffusion",
    "ACT",
    "MAE-Encoder (ACT)",
    "MAE-ACT",
    "MAE-Select (fixed view)",
    "MAE-Select",
    "MAE-Select (ACT, fixed view)",
    "MAE-Select (ACT)",
    "Scripted expert",
]
SELECT_COLUMN = "select"


class TableError(ValueError):
    """Unreadable or conflicting eval.json inputs."""


def find_reports(paths: list[str | Path]) -> list[Path]:
    """The eval.json files named by ``paths`` (files, folders holding one, or parents of such folders)."""
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_file():
            found.append(p)
        elif (p / "eval.json").is_file():
            found.append(p / "eval.json")
        elif p.is_dir():
            subs = sorted(p.glob("*/eval.json"))
            if not subs:
                raise TableError(f"{p} holds no eval.json (nor do its subfolders)")
            found.extend(subs)
        else:
            raise TableError(f"{p} does not exist")
    return list(dict.fromkeys(found))


def row_and_column(report: dict) -> tuple[str, str]:
    """The table row (method name) and the view column of one eval.json."""
    method = str(report.get("method") or "unknown")
    parts = method.split("/")
    mode = report.get("views_mode")
    if method == "expert":
        return "Scripted expert", view_label(report["views"])
    selecting = (len(parts) >= 3 and parts[2] == "select") or mode == "select"
    if selecting:
        tags = (["ACT"] if len(parts) >= 2 and parts[1] == "act" else []) + (
            ["fixed view"] if mode == "forced" else []
        )
        name = "MAE-Select" + (f" ({', '.join(tags)})" if tags else "")
        return name, (view_label(report["views"]) if mode == "forced" else SELECT_COLUMN)
    family = "/".join(parts[:2]) if len(parts) >= 3 else method
    return FAMILIES.get(family, family), view_label(report["views"])


def load(paths: list[str | Path]) -> list[dict]:
    out = []
    for path in find_reports(paths):
        try:
            report = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise TableError(f"cannot read {path}: {e}") from e
        missing = [
            k for k in ("task", "method", "views", "success_rate", "ci95", "n_episodes") if k not in report
        ]
        if missing:
            raise TableError(f"{path} lacks {missing}: not an eval.json of maeselect")
        report["_path"] = str(path)
        out.append(report)
    return out


def _column_order(columns: set[str], cameras: list[str]) -> list[str]:
    def key(c: str):
        names = c.split("+")
        return (len(names), [cameras.index(n) if n in cameras else len(cameras) for n in names], c)

    return sorted(columns - {SELECT_COLUMN}, key=key)


def make_table(reports: list[dict]) -> str:
    """The Markdown table of ``reports`` (eval.json dicts) and a line of notes below it."""
    if not reports:
        raise TableError("no eval.json to tabulate")
    cells: dict[tuple[str, str, str], dict] = {}
    tasks: dict[str, dict] = {}
    for r in reports:
        row, col = row_and_column(r)
        key = (row, r["task"], col)
        if key in cells:
            raise TableError(
                f"two results for {row} / {r['task']} / {col}: "
                f"{cells[key]['_path']} and {r['_path']}; pass one"
            )
        cells[key] = r
        t = tasks.setdefault(r["task"], {"columns": set(), "cameras": []})
        t["columns"].add(col)
        for c in r.get("cameras") or []:
            if c not in t["cameras"]:
                t["cameras"].append(c)
    header = ["Method"]
    layout: list[tuple[str, str]] = []
    known = list(registry.TASKS)  # the paper's order of tasks, then any others by name
    tasks = dict(
        sorted(tasks.items(), key=lambda kv: (known.index(kv[0]) if kv[0] in known else len(known), kv[0]))
    )
    for task, t in tasks.items():
        cols = _column_order(t["columns"], t["cameras"]) or [SELECT_COLUMN]
        layout.extend((task, c) for c in cols)
        header.extend(f"{task}: {c}" for c in cols)
    rows = sorted(
        {k[0] for k in cells}, key=lambda n: (ROW_ORDER.index(n) if n in ROW_ORDER else len(ROW_ORDER), n)
    )
    best = {task: max(r["success_rate"] for (_, tk, _), r in cells.items() if tk == task) for task in tasks}

    def cell(r: dict) -> str:
        text = format_rate(r)
        if not r.get("complete", True):
            text += f" (partial, n={r['n_episodes']})"
        return f"**{text}**" if r["success_rate"] == best[r["task"]] else text

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + [":---:"] * len(layout)) + "|"]
    for row in rows:
        out = [row]
        for i, (task, col) in enumerate(layout):
            first_of_task = i == 0 or layout[i - 1][0] != task
            span = cells.get((row, task, SELECT_COLUMN))
            if span is not None:
                out.append(cell(span) if first_of_task else "")
            elif (row, task, col) in cells:
                out.append(cell(cells[(row, task, col)]))
            else:
                out.append("–")
        lines.append("| " + " | ".join(out) + " |")
    ns = sorted({r["n_episodes"] for r in reports})
    n_text = f"{ns[0]} episodes per cell" if len(ns) == 1 else f"{ns[0]}-{ns[-1]} episodes per cell"
    notes = (
        f"Success rate [Wilson 95% interval], {n_text}. MAE-Select selects one view per chunk; its "
        "result spans its task's columns. – = not evaluated; bold = best of the task."
    )
    return "\n".join(lines) + "\n\n" + notes + "\n"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python cli.py table",
        description="Gather eval.json files into a Markdown table shaped like the paper's Table 1:\n"
        "one row per method, one column per task and camera, success rate with its 95% interval.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  python cli.py table eval/insertion_* eval/box_in_bin_* --out results.md",
    )
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="eval.json files or folders holding them")
    p.add_argument("--out", default=None, help="also write the table to this Markdown file")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        text = make_table(load(args.runs))
    except TableError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(text, end="")
    if args.out:
        atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
