"""How much a camera choice can win on the view-choice suite, from baselines only (issue 46).

For each suite task it reads the task's table (``bench/results/repro_<task>.json``, written by
``python -m bench reproduce --size bench/repro_cpu_suite.yaml``) and writes the summary
``bench/results/view_choice.json``:

- **best fixed camera**: of the one-camera Diffusion Policy rows (``dp_<camera>``), the one with the
  highest pooled rate on the *validation* seeds, reported on the test seeds;
- **per-episode oracle**: for every training seed and test episode, a success when any one-camera
  policy of that training seed solved that episode (the best fixed camera *for that episode*);
- **ceiling**: Diffusion Policy on every camera at once (``dp_both``), where it ran;
- **per stage** (where recorded): how far the best fixed camera and the oracle bring the episodes,
  stage by stage (reached, grasped, ...), which shows where the headroom is made and lost;
- **gap**: oracle minus best fixed camera, with the paired bootstrap 95% interval of
  :func:`maeselect.eval.stats.paired_bootstrap_diff` (training seeds resampled per row, test episodes
  shared);
- every row of the table (method, successes, n_episodes, train_seeds, per_seed), and for the best
  MAE-Select row its difference from the best fixed camera.

A task is listed once its one-camera rows have the same training seeds, each evaluated on the test
and validation seeds; until then it reads ``"headroom": null`` with the reason.

    .venv/bin/python -m bench headroom                 # every suite task with results
    .venv/bin/python -m bench headroom --tasks peek_pick
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bench.benchmarks import current
from bench.jsonio import atomic_json, read_json
from bench.paths import RESULTS
from bench.provenance import give_rows_own_settings
from maeselect.eval.stats import paired_bootstrap_diff, pool
from maeselect.sim.registry import task_class
from maeselect.sim.view_suite import SUITE

SIZE = "--size bench/repro_cpu_suite.yaml"
GAP_TARGET = 0.30
"""The headroom issue 46 asks for: oracle minus best fixed camera, pooled over training seeds."""


def per_seed_field(row: dict, field: str) -> dict[int, list]:
    """Training seed -> one per-episode field of a results row's test evaluation (``outcomes``: each
    success; ``stages``: each highest stage reached), only for the seeds that recorded it."""
    return {e["seed"]: e[field] for e in row.get("per_seed") or [] if e.get(field) is not None}


def outcomes(row: dict) -> dict[int, list[bool]]:
    """Training seed -> test-episode outcomes of a results row."""
    return per_seed_field(row, "outcomes")


def fixed_camera_rows(rows: dict) -> dict[str, dict]:
    """The one-camera Diffusion Policy rows of a table, by key."""
    return {k: r for k, r in rows.items() if r.get("method") == "dp" and len(r.get("views") or ()) == 1}


def oracle_row(fixed: dict[str, dict]) -> dict[int, list[bool]]:
    """Per training seed, episode j succeeds when any one-camera policy of that seed solved it."""
    per_row = [outcomes(r) for r in fixed.values()]
    seeds = sorted(set.intersection(*(set(o) for o in per_row)))
    return {s: [any(col) for col in zip(*(o[s] for o in per_row), strict=True)] for s in seeds}


def per_stage(fixed: dict[str, dict], best: str, names: list[str]) -> dict | None:
    """For each stage, the share of test episodes the best fixed camera brought that far, and the
    share any one-camera policy of the same training seed did (the oracle, stage by stage): where
    the headroom is made and where it is lost. None unless every row recorded its stages."""
    recorded = [per_seed_field(r, "stages") for r in fixed.values()]
    seeds = sorted(set.intersection(*(set(s) for s in recorded)))
    if not seeds or any(set(s) != set(seeds) for s in recorded):
        return None
    best_stages = per_seed_field(fixed[best], "stages")
    n = sum(len(best_stages[s]) for s in seeds)
    out = {}
    for k, name in enumerate(names, start=1):
        got = sum(v >= k for s in seeds for v in best_stages[s])
        any_k = sum(max(col) >= k for s in seeds for col in zip(*(r[s] for r in recorded), strict=True))
        out[name] = {"best_fixed": got / n, "oracle": any_k / n}
    return out


def rate(row: dict[int, list[bool]]) -> dict:
    """Pooled rate and Wilson interval of a seed -> outcomes mapping."""
    p = pool([{"seed": s, "successes": sum(map(bool, o)), "n_episodes": len(o)} for s, o in row.items()])
    return {k: p[k] for k in ("successes", "n_episodes", "success_rate", "ci95", "train_seeds")}


def summary_row(key: str, r: dict) -> dict:
    return {
        "row": key,
        "method": r.get("method"),
        "views": r.get("views"),
        "successes": r["successes"],
        "n_episodes": r["n_episodes"],
        "success_rate": r["success_rate"],
        "ci95": r["ci95"],
        "train_seeds": r.get("train_seeds"),
        "per_seed": [
            {k: e.get(k) for k in ("seed", "successes", "n_episodes")} for e in r.get("per_seed") or []
        ],
        **({"validation_rate": r["validation"]["success_rate"]} if r.get("validation") else {}),
    }


def headroom(rows: dict) -> tuple[dict | None, str | None]:
    """The headroom of one task's rows, or None and why it cannot be measured yet."""
    fixed = fixed_camera_rows(rows)
    if len(fixed) < 2:
        return None, f"{len(fixed)} one-camera Diffusion Policy row(s); need one per camera"
    seeds = {k: sorted(outcomes(r)) for k, r in fixed.items()}
    if len({tuple(s) for s in seeds.values()}) != 1 or not next(iter(seeds.values())):
        return None, f"the one-camera rows have different training seeds: {seeds}"
    if not all(r.get("validation") for r in fixed.values()):
        missing = [k for k, r in fixed.items() if not r.get("validation")]
        return None, f"rows without validation-seed evaluations: {missing}"
    # Ties go to the first row in the file, as reproduce.mark_chosen_on_validation breaks them.
    best = max(fixed, key=lambda k: fixed[k]["validation"]["success_rate"])
    oracle = oracle_row(fixed)
    out = {
        "train_seeds": next(iter(seeds.values())),
        "best_fixed": {"row": best, "chosen_on": "validation seeds", **rate(outcomes(fixed[best])),
                       "validation_rate": fixed[best]["validation"]["success_rate"]},
        "oracle": {"what": "per test episode and training seed, any one-camera policy solved it",
                   **rate(oracle)},
        "gap": paired_bootstrap_diff(oracle, outcomes(fixed[best])),
        "gap_target": GAP_TARGET,
    }  # fmt: skip
    out["gap_met"] = out["gap"]["diff"] >= GAP_TARGET
    if (by_stage := per_stage(fixed, best, list(fixed[best].get("stage_fractions") or {}))) is not None:
        out["per_stage"] = by_stage
    if (ceiling := rows.get("dp_both")) and outcomes(ceiling):
        out["ceiling"] = {"row": "dp_both", **rate(outcomes(ceiling))}
    return out, None


def task_summary(task: str, results: dict) -> dict:
    spec = task_class(task)
    # Rows of older settings are not compared (as in BENCHMARKS.md); a file without a size has none.
    if "size" in results:
        give_rows_own_settings(results)  # rows stored under an older digest of the same size stay current
        rows = current(results)
    else:
        rows = results.get("rows", {})
    measured, why = headroom(rows)
    out = {
        "role": "tuning" if spec.role == "tune" else "judged",
        "cameras": list(spec.default_cameras),
        "headroom": measured,
        **({"headroom_missing": why} if why else {}),
        "rows": [summary_row(k, r) for k, r in rows.items()],
    }
    selectors = {k: r for k, r in rows.items() if r.get("method") == "mae_select" and outcomes(r)}
    if measured and selectors:
        best_sel = max(selectors, key=lambda k: (selectors[k]["success_rate"], k))
        fixed = rows[measured["best_fixed"]["row"]]
        out["best_mae_select"] = best_sel
        out["diff_vs_best_fixed"] = paired_bootstrap_diff(outcomes(selectors[best_sel]), outcomes(fixed))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench headroom", description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", default=",".join(SUITE), help=f"suite tasks (default: {','.join(SUITE)})")
    ap.add_argument("--results", default=str(RESULTS), help="folder of repro_<task>.json (bench/results)")
    ap.add_argument("--out", default=None, help="summary file (default: <results>/view_choice.json)")
    args = ap.parse_args(argv)
    folder = Path(args.results)
    tasks = [t for t in args.tasks.split(",") if t]
    unknown = [t for t in tasks if t not in SUITE]
    if unknown:
        raise SystemExit(f"headroom: --tasks: {unknown} not in the suite; valid: {', '.join(SUITE)}")
    summary = {}
    for task in tasks:
        path = folder / f"repro_{task}.json"
        if not path.is_file():
            print(f"{task}: no {path} yet (python -m bench reproduce --task {task} {SIZE})")
            continue
        summary[task] = s = task_summary(task, read_json(path))
        h = s["headroom"]
        if h is None:
            print(f"{task}: headroom not measurable yet: {s['headroom_missing']}")
            continue
        b, o, g = h["best_fixed"], h["oracle"], h["gap"]
        print(
            f"{task}: best fixed {b['row']} {b['successes']}/{b['n_episodes']}, oracle "
            f"{o['successes']}/{o['n_episodes']}, gap {100 * g['diff']:+.0f} points "
            f"[{100 * g['ci95'][0]:+.0f}, {100 * g['ci95'][1]:+.0f}] over seeds {h['train_seeds']}"
            f" ({'meets' if h['gap_met'] else 'below'} the {100 * GAP_TARGET:.0f}-point target)"
        )
    if not summary:
        return 1
    out = Path(args.out) if args.out else folder / "view_choice.json"
    atomic_json(out, summary)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
