"""BENCHMARKS.md and ``bench/results/run_logs.md``, generated from ``bench/results/**/repro_*.json``.

BENCHMARKS.md (at most :data:`MAX_LINES` lines) holds: where things stand (:data:`STANDING`, whose
every figure is a ``{{folder:task:row}}`` placeholder filled from the JSON), the current tables, the
equal wall-clock and other-size tables of each results subfolder, MAE-Select against the fixed
camera chosen on validation seeds, the peers (``bench/BENCHMARKS_peers.md``), and the commands that
reproduce each table. Per-row run logs (times, steps, chunk L1, commits, views chosen per phase,
commands) go to ``bench/results/run_logs.md``. Nothing is pasted from a notebook: the lab notes are
in docs/history/.

    .venv/bin/python -m bench.benchmarks          # or: python -m bench.reproduce --report
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import textwrap
from pathlib import Path

from bench.jsonio import read_json
from bench.paths import RESULTS, ROOT
from bench.provenance import give_rows_own_settings, row_is_current, stale_note
from bench.rows import table_titles
from maeselect.sim.view_suite import SUITE

PEERS = ROOT / "bench" / "BENCHMARKS_peers.md"
MAX_LINES = int(os.environ.get("BENCH_MAX_LINES", 400))
STANDING_LINES = 40

STANDING = """\
**MAE-Select ties the best fixed camera on the tuning task and loses on both judged tasks.** Its best
variant gives every camera its own decoder and its own copy of the MV-MAE (`decoder_per_view`,
`phi_per_view`) and trains the selector with the counterfactual objective. On the tuning task
`box_in_bin` it places {{.:box_in_bin:mae_select_cf_per_view}} beside MAE-Diffusion left's
{{.:box_in_bin:mae_diffusion_left}}. On the judged task `box_in_bin_disturbance` it places
{{.:box_in_bin_disturbance:mae_select_cf_all_per_view}} against MAE-Diffusion left's
{{.:box_in_bin_disturbance:mae_diffusion_left}}; at the plateau budget (16 epochs)
{{epochs16:box_in_bin_disturbance:mae_select_cf_all_per_view}} against
{{epochs16:box_in_bin_disturbance:mae_diffusion_left}}, and from training seeds 1 and 2
{{epochs16:box_in_bin_disturbance:mae_select_cf_all_per_view_seed1}} and
{{epochs16:box_in_bin_disturbance:mae_select_cf_all_per_view_seed2}} against
{{epochs16:box_in_bin_disturbance:mae_diffusion_left_seed1}} and
{{epochs16:box_in_bin_disturbance:mae_diffusion_left_seed2}}: training chance moves a row a long way,
and the gap stays. On `box_in_cabinet` it places {{.:box_in_cabinet:mae_select_cf_all_per_view}} against
Diffusion Policy left's {{.:box_in_cabinet:dp_left}}; at 16 epochs on one collection of the
demonstrations throughout (`epochs16_machine2`)
{{epochs16_machine2:box_in_cabinet:mae_select_cf_all_per_view}} against
{{epochs16_machine2:box_in_cabinet:dp_left}}, where the paper's MAE-Select places
{{epochs16_machine2:box_in_cabinet:mae_select}} and MAE-Diffusion left trained on Eq. 5's chunk pairs
{{epochs16_machine2:box_in_cabinet:mae_diffusion_left_pairs}}.

Why, measured step by step in issue 18 (the notebook: docs/history/benchmarks-notebook.md): the paper's
straight-through estimator passes on no information about which camera helps, and the counterfactual
objective does; what loses is the one policy that must act from every camera. A decoder per camera gives
back the reach, a phi per camera the grasp and the lift; carrying the box into the bin still loses, and
Eq. 5's chunk-pair training costs a one-camera policy as much: on `box_in_bin_disturbance` at 16 epochs
MAE-Diffusion left on the pairs places {{epochs16:box_in_bin_disturbance:mae_diffusion_left_pairs}},
{{epochs16:box_in_bin_disturbance:mae_diffusion_left_pairs_seed1}} and
{{epochs16:box_in_bin_disturbance:mae_diffusion_left_pairs_seed2}} over three training seeds.

Which task tuned what: nothing was tuned on a judged task. The CPU size was chosen on baseline probes
only (Diffusion Policy, ACT, MAE-Diffusion, never MAE-Select; the diffusion decoder's settings on
`phone_on_base`; see `bench/repro_cpu.yaml`), the box tasks' `state_dropout: 0.5` on a Diffusion Policy
probe before any box-task MAE-Select run. The selector objectives' options were fixed before any run;
camera schedules were chosen on `box_in_bin`; the `lambda2: 0`, `phi_views`, `lambda1: 1`, no-clip,
chunk-pair and `_indep` rows are diagnoses on the judged tasks and set nothing for other rows; the
`seeds` rows change only the training seed.
"""
"""Where things stand, by hand; ``{{folder:task:row}}`` (``.``: bench/results itself; ``row@view``:
a view-agnostic row's evaluation on one camera) becomes ``k/n [lo%, hi%]`` from that row's JSON."""

PLACEHOLDER = re.compile(r"\{\{([\w.]+):(\w+):(\w+)(?:@(\w+))?\}\}")


def quoted(r: dict) -> str:
    """``k/n [lo%, hi%]``: a row's pooled successes with the Wilson interval its JSON records."""
    lo, hi = r["ci95"]
    return f"{r['successes']}/{r['n_episodes']} [{lo:.0%}, {hi:.0%}]"


def fill_standing(text: str, found: dict[tuple[str, str], dict]) -> str:
    """``text`` with every placeholder filled from ``found`` ((folder, task) -> results JSON). A
    placeholder naming no stored current row is an error naming it, so the page never quotes a
    figure the JSON does not hold."""

    def one(m: re.Match) -> str:
        folder, task, key, view = m.groups()
        d = found.get((folder, task))
        r = (d or {}).get("rows", {}).get(key)
        if r is None or not row_is_current(r, d["size"]):
            have = sorted(f"{f}:{t}" for f, t in found)
            raise SystemExit(f"benchmarks: STANDING: {m.group(0)} names no current row; results: {have}")
        if view:
            r = (r.get("view_evals") or {}).get(view) or {}
            if not r:
                raise SystemExit(f"benchmarks: STANDING: {m.group(0)}: the row has no evaluation on {view!r}")
        return quoted(r)

    return PLACEHOLDER.sub(one, text)


def pct(r: dict) -> str:
    lo, hi = r["ci95"]
    return f"{r['success_rate']:.0%} [{lo:.0%}, {hi:.0%}] ({r['successes']}/{r['n_episodes']})"


def current(d: dict) -> dict:
    """The rows of one results file run with its latest settings (older ones are not compared)."""
    return {k: r for k, r in d["rows"].items() if row_is_current(r, d["size"])}


def in_table(r: dict, table: str) -> bool:
    """Whether row ``r`` belongs in ``table``: Table 3 also shows Table 1's MAE-Diffusion runs."""
    return r["table"] == table or (table == "table3" and r["label"] == "MAE-Diffusion")


def stages_cell(r: dict) -> str:
    """The percentage of episodes that reached each stage of the task, in order (``100 / 62 / 8 / 0``)."""
    return " / ".join(f"{100 * v:.0f}" for v in r["stage_fractions"].values())


def expand_view_evals(rows: dict) -> dict:
    """Rows evaluated on each camera in turn (``view_evals``) become one entry per camera column."""
    out = {}
    for key, r in rows.items():
        if not r.get("view_evals"):
            out[key] = r
            continue
        for view, ev in r["view_evals"].items():
            out[f"{key}@{view}"] = {**r, **ev, "column": view, "views": [view]}
    return out


def table_md(table: str, results: list[dict], cell=pct) -> list[str]:
    """A paper-style table: one row label, one column per (task, view); ``cell`` formats a row."""
    results = [{**d, "rows": expand_view_evals(current(d))} for d in results]
    cols = []
    for d in results:
        if not any(r["table"] == table for r in d["rows"].values()):  # borrowed rows alone: no column
            continue
        rows = [r for r in d["rows"].values() if in_table(r, table)]
        if not rows:
            continue
        for c in [*d["cameras"], "both", "select"]:
            if any(r["column"] == c for r in rows):
                cols.append((d["task"], c))
    if not cols:
        return []
    labels, selecting = [], set()
    for d in results:
        for r in d["rows"].values():
            if in_table(r, table) and r["label"] not in labels:
                labels.append(r["label"])
            if r["views"] == "select":
                selecting.add(r["label"])
    labels.sort(key=lambda label: label in selecting)  # the paper's order: fixed-view baselines first
    lines = ["| method | " + " | ".join(f"{t} {c}" for t, c in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    by = {(d["task"], r["label"], r["column"]): r for d in results for r in d["rows"].values()}
    for label in labels:
        cells = [cell(by[(t, label, c)]) if (t, label, c) in by else "" for t, c in cols]
        if any(cells):
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def epochs_cell(r: dict) -> str:
    """A wall-clock table's cell: the success with its interval, and the epochs the budget gave."""
    return f"{pct(r)}, {r['epochs']} ep"


def stages_png(d: dict, folder: Path) -> Path | None:
    """One picture per task in ``folder``, ``repro_<task>_stages.png``, from its results JSON: for every row
    (a view-agnostic row once per camera), the success rate with its 95% Wilson interval, and beside
    it the fraction of the evaluation episodes that reached each stage of the task.
    """
    rows = expand_view_evals(current(d))
    rows = dict(sorted(rows.items(), key=lambda kv: (kv[1]["views"] == "select", kv[0]), reverse=True))
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from maeselect.eval.plots import save_figure

    keys = list(rows)
    stages = list(next(iter(rows.values()))["stage_fractions"])
    n = next(iter(rows.values()))["n_episodes"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 1.2 + 0.32 * len(keys)), sharey=True)
    y = range(len(keys))
    rate = [rows[k]["success_rate"] for k in keys]
    lo = [rows[k]["success_rate"] - rows[k]["ci95"][0] for k in keys]
    hi = [rows[k]["ci95"][1] - rows[k]["success_rate"] for k in keys]
    colors = ["tab:red" if rows[k]["views"] == "select" else "tab:blue" for k in keys]
    a1.barh(y, rate, xerr=[lo, hi], color=colors, alpha=0.8, capsize=2)
    a1.set_yticks(list(y), keys, fontsize=7)
    a1.set_xlim(0, 1)
    a1.set_xlabel(
        f"success over {n} episodes, 95% Wilson interval (red: the policy chooses its camera)", fontsize=7
    )
    width = 0.8 / len(stages)
    for i, stage in enumerate(stages):
        a2.barh(
            [k + (i - (len(stages) - 1) / 2) * width for k in y],
            [rows[key]["stage_fractions"].get(stage, 0.0) for key in keys],
            width,
            label=stage,
        )
    a2.set_xlim(0, 1)
    a2.set_xlabel("fraction of episodes that reached each stage", fontsize=7)
    a2.legend(fontsize=6, loc="lower right")
    fig.suptitle(f"{d['task']}: every row, the same demonstrations and evaluation seeds", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, folder / f"repro_{d['task']}_stages.png")


def views_png(d: dict, folder: Path) -> Path | None:
    """``repro_<task>_views_per_phase.png``: for each current row that chose its camera, the share of
    each camera among the chunks that started in each task phase."""
    rows = {
        k: r for k, r in current(d).items() if r["views"] == "select" and r["view_counts"].get("per_stage")
    }
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from maeselect.eval.plots import save_figure

    cams = d["cameras"]
    fig, axes = plt.subplots(1, len(rows), figsize=(2.2 * len(rows) + 1, 2.6), sharey=True, squeeze=False)
    for ax, (key, r) in zip(axes[0], rows.items(), strict=True):
        per = {p: c for p, c in r["view_counts"]["per_stage"].items() if sum(c.values())}
        bottom = [0.0] * len(per)
        for cam in cams:
            share = [c[cam] / sum(c.values()) for c in per.values()]
            ax.bar(list(per), share, bottom=bottom, label=cam)
            bottom = [b + v for b, v in zip(bottom, share, strict=True)]
        ax.set_title(key, fontsize=7)
        ax.tick_params(axis="x", labelsize=6, rotation=30)
    axes[0][0].set_ylabel("share of chunks", fontsize=7)
    axes[0][-1].legend(fontsize=6)
    fig.suptitle(f"{d['task']}: the camera chosen, per task phase", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, folder / f"repro_{d['task']}_views_per_phase.png")


def latest(found: dict[tuple[str, str], dict]) -> str:
    """The day the newest stored row finished: the date of the page's figures, read from the JSON."""
    days = [r.get("finished", "")[:10] for d in found.values() for r in d["rows"].values()]
    return max((d for d in days if d), default="no rows yet")


def standing_md(found: dict[tuple[str, str], dict], folder: Path = RESULTS) -> list[str]:
    """The standing text, filled from bench/results; from another results folder (a test's, or one
    holding none of the files it quotes), a line that says so instead."""
    named = {(m.group(1), m.group(2)) for m in PLACEHOLDER.finditer(STANDING)}
    if folder.resolve() != RESULTS.resolve() or not named & set(found):
        return ["## Where things stand", "", "(Its figures are read from bench/results' own files.)", ""]
    # Filled figures are shorter than their placeholders: each paragraph is wrapped again.
    paragraphs = fill_standing(STANDING, found).strip().split("\n\n")
    body = "\n\n".join(textwrap.fill(" ".join(p.split()), 104) for p in paragraphs).splitlines()
    if len(body) + 2 > STANDING_LINES:
        raise SystemExit(f"benchmarks: STANDING is {len(body) + 2} lines; at most {STANDING_LINES}")
    return [f"## Where things stand (results up to {latest(found)})", "", *body, ""]


def sub_title(folder: str, d: dict) -> str:
    s = d["size"]
    if s.get("budget"):
        return f"{d['task']}: equal training wall-clock, {s['budget']['wall_clock_s'] / 60:.1f} min a row"
    pair = f", cameras {' and '.join(s['cameras'])}" if s.get("cameras") else ""
    return f"{d['task']}: {s['policy']['trainer']['max_epochs']} epochs a row{pair}"


def budget_note(d: dict) -> str:
    """What a wall-clock budget gave each row: the epochs nearest to it at the row's time per epoch."""
    b = d["size"].get("budget")
    if not b:
        return ""
    other = b.get("time_from")
    where = f"`{other}`'s equal-epoch table" if other and other != d["task"] else "the equal-epoch table"
    s = b["wall_clock_s"]
    return f"; every row trained the whole epochs nearest to {s:.0f} s at its time per epoch in {where}"


def sub_md(folder: str, d: dict) -> list[str]:
    """One results subfolder's rows at their size (more epochs, another MV-MAE or camera pair, a
    wall-clock budget), one line a row: its success, how far it got, its epochs."""
    mae = (d.get("mae") or {}).get("ckpt_sha256")
    out = [
        f"### {sub_title(folder, d)} (`bench/results/{folder}/`)",
        "",
        f"Size file `bench/{d['size_file']}`"
        + (f"; MV-MAE sha256 {mae[:8]}" if mae else "")
        + budget_note(d)
        + ". Stages: "
        + " / ".join(next(iter(d["rows"].values()))["stage_fractions"])
        + ".",
        "",
        "| row | success | stages, % | epochs |",
        "|---|---|---|---|",
    ]
    for key, r in expand_view_evals(d["rows"]).items():
        note = stale_note(r, d)
        out.append(f"| `{key}` | {pct(r)}{note} | {stages_cell(r)} | {r['epochs']} |")
    return [*out, ""]


def chosen_md(found: dict[tuple[str, str], dict]) -> list[str]:
    """MAE-Select against the fixed camera chosen on validation seeds (issue 45.4), on test seeds."""
    out = ["## MAE-Select against the fixed camera chosen on validation seeds", ""]
    pairs = []
    for (folder, task), d in found.items():
        rows = current(d)
        chosen = [(k, r) for k, r in rows.items() if r.get("chosen_on_validation")]
        for k, r in chosen:
            for sk, sr in rows.items():
                if sr["views"] == "select" and sr["table"] == r["table"] and sk in (d.get("compare") or {}):
                    pairs.append((folder, task, k, r, sk, sr, d["compare"][sk]))
    if not pairs:
        return [
            *out,
            "No results file has fixed-view rows evaluated on validation seeds yet: a size file's "
            "`eval.validation_seed` (and `validation_episodes`) evaluates them there, the best is marked "
            "`chosen_on_validation`, and MAE-Select is compared with it here on the test seeds.",
            "",
        ]
    out += [
        "| folder | task | chosen fixed row (validation) | MAE-Select row | test: fixed | test: MAE-Select "
        "| difference, 95% paired bootstrap |",
        "|---|---|---|---|---|---|---|",
    ]
    for folder, task, k, r, sk, sr, cmp in pairs:
        val = r["validation"]
        diff = (
            f"{cmp['diff']:+.0%} [{cmp['ci95'][0]:+.0%}, {cmp['ci95'][1]:+.0%}]"
            if cmp.get("diff") is not None
            else ("no per-episode outcomes")
        )
        out.append(
            f"| {folder} | {task} | `{k}` ({val['successes']}/{val['n_episodes']}) | `{sk}` | {pct(r)} "
            f"| {pct(sr)} | {diff} |"
        )
    return [*out, ""]


def headroom_cells(t: dict) -> list[str]:
    """One suite task's headroom cells from its ``view_choice.json`` entry."""
    h = t.get("headroom")
    if not h:
        return ["-", f"not yet: {t.get('headroom_missing', 'no one-camera rows')}", "", "", ""]
    gap = h["gap"]
    lo, hi = gap["ci95"]
    ceiling = h.get("ceiling")
    return [
        ", ".join(map(str, h["train_seeds"])),
        f"`{h['best_fixed']['row']}` {pct(h['best_fixed'])}",
        pct(h["oracle"]),
        f"{100 * gap['diff']:+.0f} [{100 * lo:+.0f}, {100 * hi:+.0f}]"
        + ("" if h["gap_met"] else f" (below {100 * h['gap_target']:.0f})"),
        pct(ceiling) if ceiling else "not run",
    ]


def suite_md(suite: list[dict], folder: Path) -> list[str]:
    """The view-choice suite (issue 46): each task's rows, then the headroom of ``view_choice.json``."""
    if not suite:
        return []
    out = [
        "## The view-choice suite: where the camera decides",
        "",
        "Tasks where a divider hides the box or the bin from half the cameras (`docs/tasks.md`), at the "
        "CPU size with validation seeds 200000-200049 (`bench/repro_cpu_suite.yaml`). Each row is pooled "
        "over its training seeds.",
        "",
    ]
    for d in suite:
        lines = table_md("table1", [d])
        if lines:
            out += [f"`{d['task']}`:", "", *lines, ""]
    path = folder / "view_choice.json"
    if path.is_file():
        out += [
            "Headroom from baselines only (`python -m bench headroom`, `bench/results/view_choice.json`): "
            "the best one-camera Diffusion Policy chosen on the validation seeds, reported on the test "
            "seeds; the per-episode oracle (an episode counts when any one-camera policy of the same "
            "training seed solved it); their difference with the paired bootstrap 95% interval, in points; "
            "Diffusion Policy on every camera as the ceiling.",
            "",
            "| task | role | cameras | training seeds | best fixed camera | per-episode oracle | gap "
            "| ceiling |",
            "|---|---|---|---|---|---|---|---|",
        ]
        choice = read_json(path)
        for task, t in choice.items():
            cells = [f"`{task}`", t["role"], str(len(t["cameras"])), *headroom_cells(t)]
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
        for task, t in choice.items():
            if by := (t.get("headroom") or {}).get("per_stage"):
                steps = ", ".join(f"{k} {v['best_fixed']:.0%} → {v['oracle']:.0%}" for k, v in by.items())
                head = f"`{task}` stage by stage, best fixed camera → oracle (episodes reaching it)"
                out += [f"{head}: {steps}.", ""]
    return out


def peers_md() -> list[str]:
    """The peers page's summary (its text up to its first subsection) and its command block; the
    whole page, with the speed and the differences, stays in ``bench/BENCHMARKS_peers.md``."""
    if not PEERS.exists():
        return []
    text = PEERS.read_text()
    head = text.split("\n### ", 1)[0].rstrip()
    run = re.search(r"```bash\n.*?```", text, flags=re.S)
    more = "Training speed, what is the same and what is LeRobot's own, and the caveats: "
    return [
        head,
        "",
        more + f"[{PEERS.relative_to(ROOT)}]({PEERS.relative_to(ROOT)}).",
        "",
        *([run.group(0), ""] if run else []),
    ]


def commands_md(found: dict[tuple[str, str], dict]) -> list[str]:
    """How to reproduce each table: one command per (results folder, task), its tables named."""
    out = [
        "## How to reproduce each table",
        "",
        "From the repository root; a call resumes where an earlier one stopped, `--train-seeds 0,1,2` "
        "trains every row once per seed, and `--report` alone rebuilds this page and "
        "`bench/results/run_logs.md` (each row's exact fit command is there and in its JSON).",
        "",
        "```bash",
    ]
    for (folder, task), d in found.items():
        tables = list(dict.fromkeys(r["table"] for r in d["rows"].values()))
        more = "" if folder == "." else f" --size bench/{d['size_file']} --results bench/results/{folder}"
        out.append(f".venv/bin/python -m bench.reproduce --task {task} --tables {','.join(tables)}{more}")
    out += [".venv/bin/python -m bench.reproduce --report", "```", ""]
    return out


def benchmarks_md(found: dict[tuple[str, str], dict], folder: Path) -> str:
    """The page: ``found`` maps (results subfolder or ``.``, task) to its results JSON."""
    main = [d for (f, _), d in found.items() if f == "." and d["task"] not in SUITE]
    suite = [d for (f, _), d in found.items() if f == "." and d["task"] in SUITE]
    out = [
        "# BENCHMARKS: the paper's comparison at CPU scale",
        "",
        "Generated by `python -m bench.reproduce --report` (`bench/benchmarks.py`) from "
        "`bench/results/**/repro_*.json`; do not edit by hand. Success over the same 50 fixed test seeds "
        "(100000-100049) for every row, with its 95% Wilson interval and the successes; the rows of a "
        "task train on the same demonstrations for the same epochs. Per-row run logs: "
        "[bench/results/run_logs.md](bench/results/run_logs.md).",
        "",
        *standing_md(found, folder),
    ]
    for table, title in table_titles().items():
        lines = table_md(table, main)
        if lines:
            out += [f"## {title}", "", *lines, ""]
    for d in main:
        pics = [
            (f"{d['task']}: every row's success and stages reached", f"repro_{d['task']}_stages.png"),
            (f"{d['task']}: the camera chosen per task phase", f"repro_{d['task']}_views_per_phase.png"),
            (
                f"{d['task']}: the MV-MAE's reconstructions, last epoch",
                f"repro_{d['task']}_mae_reconstruction.png",
            ),
        ]
        links = [f"[{alt}]({p})" for alt, name in pics if (p := picture(name, folder)) is not None]
        if links:
            out.append("- " + "; ".join(links))
    out += suite_md(suite, folder)
    out += ["", "## The same rows at other sizes (results subfolders)", ""]
    for (f, _), d in found.items():
        if f != ".":
            out += sub_md(f, d)
    out += chosen_md(found)
    out += peers_md()
    out += commands_md(found)
    text = "\n".join(out) + "\n"
    if (n := text.count("\n")) > MAX_LINES:
        raise SystemExit(f"benchmarks: BENCHMARKS.md would be {n} lines; at most {MAX_LINES}")
    return text


def run_logs_md(found: dict[tuple[str, str], dict], folder: Path) -> str:
    """Every row's run: time, steps, chunk L1, threads, commit, provenance notes, the views chosen
    per phase, the stages reached per table and the exact command (links relative to ``folder``)."""
    out = [
        "# Run logs of the reproduction (generated)",
        "",
        "Generated with BENCHMARKS.md by `python -m bench.reproduce --report` from the same JSON; the "
        "run folders under `repro/` do not travel with the repository, these records do.",
        "",
    ]
    for (f, task), d in found.items():
        where = "bench/results" if f == "." else f"bench/results/{f}"
        out += [f"## {task} (`{where}/repro_{task}.json`)", ""]
        out.append(
            f"Demonstrations: {d['size']['episodes']}, collected at {d['size']['collect_image_size']} px "
            f"({(d.get('collect') or {}).get('collect_wall_s', '?')} s). Host: {d.get('host', '?')}."
            + (
                f" MV-MAE: {d['mae']['train_wall_s'] / 60:.1f} min, "
                f"sha256 {d['mae'].get('ckpt_sha256', '?')[:8]}."
                if d.get("mae")
                else ""
            )
        )
        out += [
            "",
            "| row | success | seeds | val L1 | train min | steps (epochs) | eval s | threads | commit |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for key, r in d["rows"].items():
            l1 = r.get("val_action_l1")
            seeds = ",".join(str(s) for s in r.get("train_seeds") or []) or "-"
            out.append(
                f"| `{key}` | {pct(r)}{stale_note(r, d)} | {seeds} | {'-' if l1 is None else f'{l1:.4f}'} | "
                f"{r['train_wall_s'] / 60:.1f} | {r['steps']} ({r['epochs']}) | {r['eval_wall_s']:.0f} | "
                f"{r['threads']} | {r['commit']} |"
            )
        if f == ".":
            order = " / ".join(next(iter(d["rows"].values()))["stage_fractions"])
            for table, title in table_titles().items():
                lines = table_md(table, [d], cell=stages_cell)
                if lines:
                    out += [
                        "",
                        f"Stages reached, % of the episodes, {title} ({task}: {order}; the last is success):",
                        "",
                        *lines,
                    ]
        for key, r in d["rows"].items():
            ps = (r.get("view_counts") or {}).get("per_stage") or {}
            if r["views"] != "select" or not ps:
                continue
            cams = list(r["view_counts"]["overall"])
            out += [
                "",
                f"`{key}`: views chosen per task phase (chunks that started in it, over all episodes):",
                "",
                "| phase | " + " | ".join(cams) + " |",
                "|---" * (len(cams) + 1) + "|",
            ]
            out += [
                f"| {p} | " + " | ".join(str(c[k]) for k in cams) + " |"
                for p, c in ps.items()
                if sum(c.values())
            ]
            if f == "." and (folder / f"repro_{task}_{key}_views.png").exists():
                out += [
                    "",
                    f"![`{key}`: the view chosen at each chunk of each episode]"
                    f"(repro_{task}_{key}_views.png)",
                ]
        out += ["", "Commands, run from the repository root:", ""]
        out += [f"- `{key}`: `{r['command']}`" for key, r in d["rows"].items()]
        out.append("")
    return "\n".join(out) + "\n"


def picture(name: str, folder: Path) -> Path | None:
    """``folder/name`` relative to the repository (as BENCHMARKS.md links it), if it exists."""
    path = folder / name
    if not path.exists():
        return None
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def gather(folder: Path) -> dict[tuple[str, str], dict]:
    """Every results file with rows: ``folder/repro_*.json`` under ``.``, then each subfolder's."""
    found = {}
    for path in [*sorted(folder.glob("repro_*.json")), *sorted(folder.glob("*/repro_*.json"))]:
        d = read_json(path)
        if not d.get("rows"):
            continue
        give_rows_own_settings(d)  # rows stored under an older digest of the same size stay current
        found[("." if path.parent == folder else path.parent.name, d["task"])] = d
    return found


def write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")  # two calls ending together: two names
    tmp.write_text(text)
    os.replace(tmp, path)


def write_benchmarks(path: Path, folder: Path = RESULTS, logs: Path | None = None) -> Path:
    """BENCHMARKS.md at ``path`` and the run logs (default ``folder/run_logs.md``) from the results in
    ``folder`` and its subfolders; the pictures of the main results are drawn first."""
    found = gather(folder)
    for (f, _), d in found.items():
        if f == ".":
            stages_png(d, folder)
            views_png(d, folder)
    write_text(path, benchmarks_md(found, folder))
    write_text(logs or folder / "run_logs.md", run_logs_md(found, folder))
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--benchmarks", default=str(ROOT / "BENCHMARKS.md"), help="the Markdown file written")
    ap.add_argument("--results", default=str(RESULTS), help="the results folder read (and its subfolders)")
    a = ap.parse_args(argv)
    print(f"wrote {write_benchmarks(Path(a.benchmarks), Path(a.results))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
