"""Print docs/performance.md's speed and expert tables from the JSON files under bench/results/.

    .venv/bin/python -m bench report            # Markdown on stdout
"""

from __future__ import annotations

import argparse
import json
import sys

from bench.paths import RESULTS


def load(name: str) -> dict | None:
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def experts(d: dict) -> list[str]:
    lines = [
        f"Expert success, joint-space replay, seeds {d['seeds'][0]}..{d['seeds'][1]} (`{d['command']}`):",
        "",
        "| task | success | reward stages reached | s / episode |",
        "|---|---|---|---|",
    ]
    for task, r in d["tasks"].items():
        stages = ", ".join(f"{k} {v:.0%}" for k, v in r["stage_fractions"].items())
        lines.append(
            f"| `{task}` | {r['successes']}/{r['episodes']} ({r['success_rate']:.0%}) | {stages} | "
            f"{r['seconds_per_episode']} |"
        )
    return lines


def sim(d: dict) -> list[str]:
    lines = [
        f"Simulation (`{d['command']}`; control steps/s at 50 Hz):",
        "",
        "| task | physics only | 1 cam 96 | 2 cams 96 | 1 cam 224 | 2 cams 224 | collect / raw, 1 worker "
        "| collect / raw, 2 workers |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task, r in d["tasks"].items():
        rs = r["render_steps_per_s"]
        c = r["collection"]
        cells = [
            f"{c[w]['collect_eps_per_min']} / {c[w]['raw_eps_per_min']} ep/min ({c[w]['ratio']:.2f})"
            for w in ("workers_1", "workers_2")
        ]
        lines.append(
            f"| `{task}` | {r['physics_steps_per_s']:.0f} | {rs['1cam_96']:.0f} | {rs['2cam_96']:.0f} | "
            f"{rs['1cam_224']:.0f} | {rs['2cam_224']:.0f} | {cells[0]} | {cells[1]} |"
        )
    return lines


def loader(d: dict) -> list[str]:
    lines = [
        f"Loader (`{d['command']}`): samples/s at batch {d['batch_size']}, 2 views, 96x96, chunk pairs; "
        "MB per 400-step episode in brackets.",
        "",
        "| storage | cache=ram, workers 0 / 1 / 2 | cache=none, workers 0 / 1 / 2 |",
        "|---|---|---|",
    ]
    rows: dict = {}
    for r in d["results"]:
        rows.setdefault(r["storage"], {}).setdefault(r["cache"], {})[r["num_workers"]] = r["samples_per_s"]
    for storage, caches in rows.items():
        cells = [
            " / ".join(f"{caches.get(c, {}).get(w, float('nan')):.0f}" for w in (0, 1, 2))
            for c in ("ram", "none")
        ]
        lines.append(
            f"| {storage} ({d['file_mb_per_episode'].get(storage, '?')} MB) | {cells[0]} | {cells[1]} |"
        )
    return lines


def mae(d: dict) -> list[str]:
    lines = [
        f"MV-MAE (`{d['command']}`, {d['device']}, {d['threads']} thread(s)):",
        "",
        "| size | image / patch / width / layers | batch | fwd+bwd samples/s | context() samples/s "
        "| params | "
        "peak memory |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in d["results"]:
        c = r["config"]
        mem = (
            f"{r['peak_cuda_mb']} MB GPU"
            if r.get("peak_cuda_mb")
            else f"{r['peak_rss_growth_mb']} MB RSS growth"
        )
        lines.append(
            f"| {r['size']} | {c['image_size']} / {c['patch_size']} / {c['embed_dim']} / "
            f"{c['depth']}+{c['decoder_depth']} | {r['batch']} | {r['fwd_bwd_samples_per_s']} | "
            f"{r['context_samples_per_s']} | {r['params_m']} M | {mem} |"
        )
    return lines


def policy(d: dict) -> list[str]:
    lines = [
        f"Policies (`{d['command']}`, {d['device']}):",
        "",
        "| method | size | input | params | batch | train samples/s | latency per chunk, median / p95 |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in d["rows"]:
        lines.append(
            f"| {r['method']} | {r['size']} | {r['image_size']} px, T={r['chunk_size']} | "
            f"{r['params_m']} M | {r['batch']} | {r['train_samples_per_s']} | "
            f"{r['latency_ms_median']} / {r['latency_ms_p95']} ms |"
        )
    return lines


def perf(d: dict) -> list[str]:
    ev, ld, rd = d["evaluation"], d["loader"], d["rendering"]
    per = ev["per_episode_s"]
    lines = [
        f"Where the time goes (`{d['command']}`, {d.get('device', 'cpu')}): MAE-Select, CPU size, "
        "chunk 20, `box_in_bin`.",
        "",
        "| figure | measured | target |",
        "|---|---|---|",
        f"| loader samples/s / MAE-Select training samples/s | {ld['loader_samples_per_s']:.0f} / "
        f"{ld['mae_select_train_samples_per_s']} = {ld['ratio']} | >= {ld['target']} |",
        f"| evaluation s per episode: physics / rendering / policy | {per['physics_s']} / "
        f"{per['rendering_s']} / {per['policy_s']} | |",
        f"| rendering only the selected camera instead of both: saving | {rd['saving_fraction']:.0%} "
        f"({rd['selected_only_s_per_episode']} vs {rd['all_candidates_s_per_episode']} s per episode) | |",
    ]
    if "latency_split" in d:
        ls = d["latency_split"]
        lines.append(
            f"| policy ms per chunk: {ls['ddim_steps']} DDIM steps / 1 step; fixed part; per DDIM step "
            f"| {ls['ms_per_chunk']} / {ls['ms_per_chunk_1_step']}; {ls['ms_fixed']}; "
            f"{ls['ms_per_ddim_step']} | |"
        )
        if "chunk_duration_ms" in ls:
            lines.append(
                f"| policy latency per chunk / the chunk's duration (T / 50 Hz) | {ls['ms_per_chunk']} / "
                f"{ls['chunk_duration_ms']:.0f} ms = {ls['latency_over_chunk_duration']:.2f} | < 1 |"
            )
    for r in d.get("training_and_latency", []):
        if "latency_over_chunk_duration" in r:
            lines.append(
                f"| {r['method']} ({r['size']} size, T={r['chunk_size']}): latency per chunk / its duration "
                f"| {r['latency_ms_median']} / {r['chunk_duration_ms']:.0f} ms = "
                f"{r['latency_over_chunk_duration']:.2f} | < 1 |"
            )
    for key, size in (("targets", "CPU size, T=100"), ("targets_tables_size", "the tables' size, T=20")):
        for t in d.get(key, {}).values():
            lines.append(f"| {t['what']} ({size}) | {t['ratio']} | <= {t['bound']} |")
    for task, c in d.get("collection", {}).items():
        if task != "source":
            lines.append(
                f"| collection / raw rate, `{task}`, 1 / 2 workers | {c['workers_1']['ratio']:.2f} / "
                f"{c['workers_2']['ratio']:.2f} | >= 0.8 |"
            )
    if "plateau" in d:
        pl = d["plateau"]
        for r in pl["rows"]:
            lines.append(
                f"| minutes to a validation plateau, `{r['task']}` `{r['row']}` ({r['metric']}; epoch "
                f"{r['plateau_at_epoch']} of {r['epochs']}; from `{pl['source']}`) "
                f"| {r['minutes_to_plateau']} | <= {pl['target_minutes']:.0f} |"
            )
    return lines


def profile(d: dict) -> list[str]:
    load = ", ".join(str(x) for x in d["loadavg_before"])
    return [
        f"Where a training step goes (`{d['command']}`, {d['device']}, load average {load}): shares of a "
        "profiled step; encoder = MV-MAE or ResNet; L_MAE, decoder and selector include their backward.",
        "",
        d["table_md"],
    ]


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    for name, fn in (
        ("expert_success", experts),
        ("sim_speed", sim),
        ("loader_speed", loader),
        ("mae_speed", mae),
        ("policy_speed", policy),
        ("perf", perf),
        ("profile", profile),
        ("gpu/mae_speed", mae),
        ("gpu/perf", perf),
    ):
        d = load(name)
        if d is None and name.startswith("gpu/"):
            continue  # written by bench/gpu.sh on a GPU machine only
        if d is None:
            print(f"(no bench/results/{name}.json yet)\n")
            continue
        print("\n".join(fn(d)) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
