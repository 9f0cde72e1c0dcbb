"""Did each CPU-size row train to a validation plateau, and in how long? Writes bench/results/plateau.json.

The target of the training-speed issue: a Table 1 row at the CPU size reaches a validation plateau,
its last three epochs' ``val/loss`` within 5% of each other ((max - min) / min), in at most 60
minutes on this machine. This reads what the rows of ``bench/reproduce.py`` already logged (each
run's Lightning ``metrics.csv`` under ``repro/<task>/runs/<row>/``) and their ``train_wall_s`` from
``bench/results/repro_<task>.json``; it trains nothing. A results file whose size file names a
``subdir`` (``--results bench/results/epochs16``) is judged on the runs in ``repro/<task>/<subdir>/``.

For a row that chooses its camera ``val/loss`` holds the selector's cross-entropy too (from stage
two on), so its plateau is judged on ``val/action`` + ``val/next_action`` where logged; the row
says which metric it used. ``--metric action_l1`` judges ``val/action_l1`` instead: the sampled
chunk's error against the demonstration, which does not carry the diffusion loss's random noise
levels and draws (at the CPU size those dominate ``val/loss``'s epoch-to-epoch changes).

    .venv/bin/python -m bench plateau                 # every task of bench/results
    .venv/bin/python -m bench plateau --tasks box_in_bin --within 0.05 --minutes 60
    .venv/bin/python -m bench plateau --metric action_l1  # writes plateau_action_l1.json
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

from bench.jsonio import atomic_json
from bench.paths import RESULTS, WORK
from bench.reproduce import home_of, work_of


def epoch_losses(metrics: Path, metric: str = "loss") -> tuple[str, dict[int, float]]:
    """(metric name, {epoch: value}) of the run's validation loss (or ``action_l1``) per epoch."""
    rows = list(csv.DictReader(metrics.open()))
    if metric == "action_l1":
        per_epoch = {int(r["epoch"]): float(r["val/action_l1"]) for r in rows if r.get("val/action_l1")}
        return "val/action_l1", per_epoch
    split = any(r.get("val/next_action") for r in rows)
    name = "val/action + val/next_action" if split else "val/loss"
    out: dict[int, float] = {}
    for r in rows:
        if split and r.get("val/action") and r.get("val/next_action"):
            out[int(r["epoch"])] = float(r["val/action"]) + float(r["val/next_action"])
        elif not split and r.get("val/loss"):
            out[int(r["epoch"])] = float(r["val/loss"])
    return name, out


def plateau_epoch(losses: list[float], within: float) -> int | None:
    """The first epoch (0-based) that ends three consecutive epochs within ``within``; None if none."""
    for i in range(2, len(losses)):
        last = losses[i - 2 : i + 1]
        if (max(last) - min(last)) / min(last) <= within:
            return i
    return None


def epoch_label(epoch: int | None) -> str:
    """The epoch, counted from 1, that a 0-based ``plateau_epoch`` names; ``-`` for none."""
    return "-" if epoch is None else str(epoch + 1)


def row_report(
    task: str, key: str, run_dir: Path, row: dict, within: float, minutes: float, metric: str = "loss"
) -> dict | None:
    csvs = sorted(run_dir.glob("version_*/metrics.csv"), key=lambda p: p.stat().st_mtime)
    if not csvs:
        return None
    # The run folder may hold a rerun of the row at another budget (bench/reproduce.py replaces the
    # folder): judge only a curve of the row's own epochs.
    curves = [c for c in (epoch_losses(p, metric) for p in csvs) if row.get("epochs") in (None, len(c[1]))]
    if not curves:
        return None
    metric, per_epoch = curves[-1]
    epochs = sorted(per_epoch)
    if len(epochs) < 3:
        return None
    losses = [per_epoch[e] for e in epochs]
    last = losses[-3:]
    wall = row.get("train_wall_s")
    at = plateau_epoch(losses, within)
    at_min = None if at is None or wall is None else round(wall / len(epochs) * (at + 1) / 60, 1)
    return {
        "task": task,
        "row": key,
        "label": row.get("label", key),
        "metric": metric,
        "epochs": len(epochs),
        "losses": [round(x, 5) for x in losses],
        "last_three_spread": round((max(last) - min(last)) / min(last), 4),
        "plateaued": (max(last) - min(last)) / min(last) <= within,
        "plateau_epoch": at,
        "train_minutes": None if wall is None else round(wall / 60, 1),
        "minutes_to_plateau": at_min,
        "meets_target": at_min is not None and at_min <= minutes,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", default=str(WORK), help="bench/reproduce.py's work folder")
    ap.add_argument(
        "--tasks", default=None, help="comma-separated (default: every task with a results file in --results)"
    )
    ap.add_argument("--within", type=float, default=0.05, help="plateau: three epochs within this (0.05)")
    ap.add_argument("--minutes", type=float, default=60.0, help="the target's minutes (60)")
    ap.add_argument("--results", default=str(RESULTS), help="folder of repro_<task>.json (bench/results)")
    ap.add_argument(
        "--metric",
        choices=("loss", "action_l1"),
        default="loss",
        help="what must flatten: val/loss (the issue's criterion) or val/action_l1",
    )
    ap.add_argument(
        "--out", default=None, help="JSON written (default <results>/plateau.json, plateau_action_l1.json)"
    )
    a = ap.parse_args(argv)
    work = Path(a.work)
    # Unasked: every task of this results folder, its runs found where its size put them (a size's
    # own camera pair ran in repro/<task>_<cam>_<cam>, not a task of its own).
    found = [p.name[len("repro_") : -len(".json")] for p in Path(a.results).glob("repro_*.json")]
    tasks = a.tasks.split(",") if a.tasks else sorted(found)
    report = []
    for task in tasks:
        res = Path(a.results) / f"repro_{task}.json"
        if not res.exists():
            raise SystemExit(
                f"{res}: no results of task {task!r}; run python -m bench reproduce --task {task}"
            )
        d = json.loads(res.read_text())
        s = d.get("size", {})
        home = home_of(work_of(work, task, s), s)  # a size's ``subdir`` (and ``cameras``) hold its own runs
        for key, row in sorted(d["rows"].items()):
            got = row_report(task, key, home / "runs" / key, row, a.within, a.minutes, a.metric)
            if got is not None:
                report.append(got)
    doc = {
        "command": "python -m bench plateau " + " ".join(argv if argv is not None else sys.argv[1:]),
        "metric": a.metric,
        "within": a.within,
        "target_minutes": a.minutes,
        "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
        "rows": report,
    }
    name = "plateau.json" if a.metric == "loss" else f"plateau_{a.metric}.json"
    atomic_json(Path(a.out) if a.out else Path(a.results) / name, doc, indent=2)
    print("| task | row | epochs | last three within | plateau at epoch | train min | minutes to plateau |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in report:
        at = epoch_label(r["plateau_epoch"])
        print(f"| {r['task']} | {r['row']} | {r['epochs']} | {r['last_three_spread']:.1%} | {at} | "
              f"{r['train_minutes']} | {r['minutes_to_plateau'] or '-'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
