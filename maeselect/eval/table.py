"""``python cli.py table RUN_DIR...``: eval.json files as a Markdown table shaped like the paper's Table 1.

Rows are methods, columns are task x views: a fixed-view method (Diffusion Policy, MAE-Diffusion,
ACT, ...) fills one column per camera set it was evaluated with; MAE-Select, which chooses a view
every chunk, gives one result that spans its task's columns (Markdown has no merged cells: the
result sits in the task's first column and the rest of the span is left empty; ``–`` marks a
combination that was not evaluated). MAE-Select evaluated with one camera forced (``--views top``)
is a fixed-view row of its own. Cells read ``52% [38, 65]``: success rate and Wilson 95% interval;
the best rate of each task is bold.

Each RUN_DIR is an eval.json, a folder holding one, or a folder whose subfolders hold them.

A cell is a method on a task over its training seeds (eval.json's ``train_seed``): several
trainings of one cell are pooled (:func:`maeselect.eval.stats.pool`) and the cell shows the pooled
rate and Wilson interval, then the pooled k/N and each seed's k/n. ``--diff ROW_A ROW_B`` adds the
difference of two cells with its paired bootstrap interval
(:func:`maeselect.eval.stats.paired_bootstrap_diff`), pairing episodes by evaluation seed.

    python cli.py table eval/insertion_* eval/box_in_bin_* --out results.md
    python cli.py table eval/box_in_bin_* --diff MAE-Select MAE-Diffusion/box_in_bin/left
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from maeselect.eval import stats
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
EXPERT_ROW = "Scripted expert"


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
        return EXPERT_ROW, view_label(report["views"])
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


def train_seed_of(report: dict):
    """The training seed an eval.json records (``train_seed``), None when it records none."""
    seed = report.get("train_seed")
    return int(seed) if isinstance(seed, int) and not isinstance(seed, bool) else None


def _seed_text(seed) -> str:
    return "?" if seed is None else str(seed)


def group_cells(reports: list[dict]) -> dict[tuple[str, str, str], list[dict]]:
    """(row, task, column) -> the reports of that cell, one per training seed (sorted by seed).

    Two reports of one cell must be different trainings: the same seed twice, or two reports that
    record no seed (they could be one training evaluated twice), are refused.
    """
    cells: dict[tuple[str, str, str], list[dict]] = {}
    for r in reports:
        row, col = row_and_column(r)
        group = cells.setdefault((row, r["task"], col), [])
        seed = train_seed_of(r)
        clash = next((o for o in group if train_seed_of(o) == seed), None)
        if clash is not None:
            why = (
                f"both of training seed {seed}"
                if seed is not None
                else "neither records its training seed (train_seed)"
            )
            raise TableError(
                f"two results for {row} / {r['task']} / {col}, {why}: {clash['_path']} and {r['_path']}; "
                "pass one"
            )
        group.append(r)
    for group in cells.values():
        group.sort(key=lambda r: (train_seed_of(r) is None, train_seed_of(r) or 0))
    return cells


def pooled_cell(group: list[dict]) -> dict:
    """One cell's reports pooled over training seeds (:func:`maeselect.eval.stats.pool`), with the
    fields a cell prints: ``task``, ``complete`` and ``per_seed`` (seed, k, n, path)."""
    pooled = stats.pool(
        [
            {"seed": train_seed_of(r), "successes": int(r["successes"]), "n_episodes": int(r["n_episodes"])}
            for r in group
        ]
    )
    pooled["task"] = group[0]["task"]
    pooled["complete"] = all(r.get("complete", True) for r in group)
    for item, r in zip(pooled["per_seed"], group, strict=True):
        item["path"] = r["_path"]
    return pooled


def cell_text(cell: dict) -> str:
    """``52% [39, 65]`` for one training; with several, their pooled rate, then ``(33/150; seeds 0:
    16/50, 1: 12/50, 2: 5/50)``."""
    text = format_rate(cell)
    if len(cell["per_seed"]) > 1:
        seeds = ", ".join(
            f"{_seed_text(s['seed'])}: {s['successes']}/{s['n_episodes']}" for s in cell["per_seed"]
        )
        text += f" ({cell['successes']}/{cell['n_episodes']}; seeds {seeds})"
    if not cell["complete"]:
        text += f" (partial, n={cell['n_episodes']})"
    return text


def make_table(reports: list[dict], diffs: list[tuple[str, str]] = (), n_resamples: int = 10000) -> str:
    """The Markdown table of ``reports`` (eval.json dicts), notes below it and, for each pair of
    ``diffs`` (cell names, see :func:`find_cell`), the paired bootstrap interval of the difference."""
    if not reports:
        raise TableError("no eval.json to tabulate")
    groups = group_cells(reports)
    cells = {key: pooled_cell(group) for key, group in groups.items()}
    tasks: dict[str, dict] = {}
    for (_, task, col), group in groups.items():
        t = tasks.setdefault(task, {"columns": set(), "cameras": []})
        t["columns"].add(col)
        for r in group:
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
    best = {task: max(c["success_rate"] for (_, tk, _), c in cells.items() if tk == task) for task in tasks}

    def cell(c: dict) -> str:
        text = cell_text(c)
        return f"**{text}**" if c["success_rate"] == best[c["task"]] else text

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
    n_text = f"{ns[0]} episodes per training" if len(ns) == 1 else f"{ns[0]}-{ns[-1]} episodes per training"
    notes = [
        f"Success rate [Wilson 95% interval], {n_text}. MAE-Select selects one view per chunk; its "
        "result spans its task's columns. – = not evaluated; bold = best of the task."
    ]
    if any(len(c["per_seed"]) > 1 for c in cells.values()):
        notes.append(
            "A cell of several trainings pools them: k/N counts every episode of every training seed, "
            "and the interval is the Wilson interval of k/N; each seed's k/n follows."
        )
    unknown = [r["_path"] for r in reports if train_seed_of(r) is None and row_and_column(r)[0] != EXPERT_ROW]
    if unknown:
        notes.append(
            f"{len(unknown)} report(s) record no training seed (`train_seed`; eval.json files written "
            "before cli.py eval recorded it): each counts as one training of unknown seed (`?`): "
            + ", ".join(unknown[:3])
            + (", ..." if len(unknown) > 3 else "")
        )
    text = "\n".join(lines) + "\n\n" + "\n".join(notes) + "\n"
    for name_a, name_b in diffs:
        text += "\n" + diff_line(groups, name_a, name_b, n_resamples) + "\n"
    return text


def cell_name(key: tuple[str, str, str]) -> str:
    row, task, col = key
    return f"{row}/{task}/{col}"


def find_cell(groups: dict[tuple[str, str, str], list[dict]], name: str) -> tuple[str, str, str]:
    """The cell ``name`` names: ``ROW`` (a row with one cell) or ``ROW/TASK/VIEWS`` (as the table's
    header names it: ``MAE-Diffusion/box_in_bin/left``, ``MAE-Select/box_in_bin/select``),
    case-insensitive."""
    parts = [p.strip().lower() for p in name.split("/")]
    if len(parts) not in (1, 3):
        raise TableError(f"--diff {name!r}: name a row as ROW or ROW/TASK/VIEWS")
    found = [k for k in groups if [p.lower() for p in k[: len(parts)]] == parts]
    if len(found) == 1:
        return found[0]
    choices = ", ".join(sorted(cell_name(k) for k in groups))
    if not found:
        raise TableError(f"--diff {name!r} names no result; the results are: {choices}")
    raise TableError(
        f"--diff {name!r} names {len(found)} results: "
        + ", ".join(sorted(cell_name(k) for k in found))
        + "; name one as ROW/TASK/VIEWS"
    )


def outcomes_by_seed(group: list[dict]) -> tuple[list[int], dict]:
    """(evaluation seeds, training seed -> per-episode success in that order) of one cell's reports."""
    eval_seeds: list[int] | None = None
    outcomes: dict = {}
    for r in group:
        episodes = r.get("episodes")
        if not episodes or any("seed" not in e or "success" not in e for e in episodes):
            raise TableError(
                f"{r['_path']} has no per-episode outcomes (episodes[].seed, .success): a paired "
                "comparison needs them; evaluate again with cli.py eval"
            )
        by_seed = {int(e["seed"]): bool(e["success"]) for e in episodes}
        seeds = sorted(by_seed)
        if eval_seeds is None:
            eval_seeds = seeds
        elif seeds != eval_seeds:
            raise TableError(
                f"{r['_path']} was evaluated on other seeds than {group[0]['_path']} "
                f"({_seed_span(seeds)} against {_seed_span(eval_seeds)}): a paired comparison needs "
                "every training of both rows on the same evaluation seeds"
            )
        outcomes[train_seed_of(r)] = [by_seed[s] for s in seeds]
    return eval_seeds, outcomes


def _seed_span(seeds: list[int]) -> str:
    return f"{len(seeds)} seeds {seeds[0]}..{seeds[-1]}" if seeds else "no seeds"


def diff_line(
    groups: dict[tuple[str, str, str], list[dict]], name_a: str, name_b: str, n_resamples: int
) -> str:
    """One line: the pooled rate of cell ``name_a`` minus that of ``name_b``, with the paired
    bootstrap interval (:func:`maeselect.eval.stats.paired_bootstrap_diff`)."""
    key_a, key_b = find_cell(groups, name_a), find_cell(groups, name_b)
    if key_a == key_b:
        raise TableError(f"--diff {name_a!r} {name_b!r}: both name {cell_name(key_a)}")
    if key_a[1] != key_b[1]:
        raise TableError(
            f"--diff compares two results of one task; {cell_name(key_a)} and {cell_name(key_b)} "
            "are of different tasks"
        )
    seeds_a, a = outcomes_by_seed(groups[key_a])
    seeds_b, b = outcomes_by_seed(groups[key_b])
    if seeds_a != seeds_b:
        raise TableError(
            f"--diff: {cell_name(key_a)} was evaluated on {_seed_span(seeds_a)} and {cell_name(key_b)} "
            f"on {_seed_span(seeds_b)}; a paired comparison needs the same evaluation seeds (cli.py eval "
            "--seed, --episodes)"
        )
    d = stats.paired_bootstrap_diff(a, b, n_resamples=n_resamples)
    lo, hi = d["ci95"]
    return (
        f"{cell_name(key_a)} minus {cell_name(key_b)}: {100 * d['diff']:+.0f} points "
        f"[{100 * lo:+.0f}, {100 * hi:+.0f}] (95%, paired bootstrap over {len(a)} and {len(b)} training "
        f"seed(s) and {len(seeds_a)} evaluation seeds, {d['n_resamples']} resamples)"
    )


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
    p.add_argument(
        "--diff",
        nargs=2,
        action="append",
        default=[],
        metavar=("ROW_A", "ROW_B"),
        help="also the difference of two results (ROW, or ROW/TASK/VIEWS as in the table) with its "
        "paired bootstrap interval over training seeds and evaluation episodes; repeatable",
    )
    p.add_argument("--resamples", type=int, default=10000, help="bootstrap resamples for --diff (10000)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        text = make_table(load(args.runs), [tuple(d) for d in args.diff], n_resamples=args.resamples)
    except (TableError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(text, end="")
    if args.out:
        atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
