"""CPU-scale reproduction of the paper's comparison (Tables 1-3): the runner.

For one task it trains every row of the tables asked for on the same demonstrations and budget,
then evaluates each on the same fixed seeds. The rows are data (``bench/rows/<table>.yaml``, read by
:mod:`bench.rows`); what each row was trained on is recorded by :mod:`bench.provenance`; the
document is :mod:`bench.benchmarks`. Every row is a configuration of the experiment configs
(``configs/<task>_<method>.yaml``) plus ``configs/cpu.yaml`` plus this benchmark's fixed CPU size
(``bench/repro_cpu.yaml``: image size, chunk, batch and epochs, each decoder's ResNet, the diffusion
decoder's settings, the selector, and ``per_task`` additions read by one task's rows). MV-MAE rows
load one MV-MAE pretrained on the same demonstrations (stage 0, ``configs/mae/<task>.yaml`` plus
``configs/mae/cpu.yaml`` plus the ``mae`` part of the size file).

Results go to ``bench/results/repro_<task>.json`` after every row (atomically), so an interrupted
run resumes where it stopped; a row whose settings changed is run again, and so is an MAE row
trained on another MV-MAE or other demonstrations than the task's on disk. A row whose fit was
interrupted goes on from its last finished epoch (``last.ckpt``), unless ``--fresh``. Calls with
other ``--rows`` of the same task may run side by side. ``BENCHMARKS.md`` is rebuilt from every
``repro_*.json`` at the end (or alone with ``--report``).

    .venv/bin/python -m bench.reproduce --task box_in_cabinet --tables table1       # ~1.5 h, 2 cores
    .venv/bin/python -m bench.reproduce --task box_in_cabinet --tables table1 --train-seeds 0,1,2
    .venv/bin/python -m bench.reproduce --report                                    # BENCHMARKS.md only

**Training seeds** (issue 45.3). ``--train-seeds 0,1,2`` trains each row once per seed
(``--seed_everything``; the configs' own is 0), runs in ``repro/<task>/runs/<row>/seed<s>`` (seed 0
keeps ``runs/<row>``, where every row trained before this option lies). A row's record keeps
``train_seeds`` and ``per_seed`` (each seed's successes and per-episode outcomes) beside the pooled
``successes`` / ``n_episodes`` / ``success_rate`` / ``ci95`` (:func:`maeselect.eval.stats.pool`);
each seed resumes on its own.

**Validation seeds** (issue 45.4). A size file's ``eval.validation_seed`` (with
``eval.validation_episodes``) evaluates the fixed-view rows on those seeds too; the report picks the
best fixed camera on them and compares MAE-Select with it on the test seeds only.

Training runs go to ``repro/`` (ignored by git): ``repro/<task>/runs/<row>``, evaluations to
``repro/<task>/eval/<row>`` (eval.json, episodes.jsonl, views.png), logs next to them.

**Equal wall-clock tables** (issue 18). A size file may name a ``base`` size file it extends and a
``budget``: ``{wall_clock_s: W, reference: <results folder>}``. Each row then trains for the whole
epochs nearest to W seconds at its own time per epoch, read from the same row of the reference
(equal-epoch) results, which must have the same settings but the epochs. ``time_from: <task>`` takes
the times per epoch from another task's equal-epoch rows, where each row's epoch is the same work
(checked). A row whose epochs come out equal to its reference row's is that row, reused. ``subdir``
keeps such runs apart (``repro/<task>/<subdir>/runs/<row>``).

**Another camera pair.** A size file's ``cameras: [top, wrist]`` runs every row on those cameras:
its own demonstrations and MV-MAE in ``repro/<task>_top_wrist``, settings digests that include the
cameras, and a results folder of its own (``--results``).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import yaml

from bench import benchmarks
from bench.fit import csv_logger, fit_command, split_configs
from bench.jsonio import atomic_json
from bench.paths import RESULTS, ROOT
from bench.provenance import (  # noqa: F401  (file_sha256 ... final_states: other tools read them here)
    atomic_copy,
    current_mae,
    data_digest,
    data_digests,
    digest,
    export_mae,
    file_sha256,
    final_states,
    give_rows_own_settings,
    install_mae,
    older_digests,
    on_other_data,
    on_other_mae,
    parts_of,
    row_is_current,
    row_settings,
    torch_load,
    weights_sha256,
)
from bench.rows import FAST, TABLES, Plan, Row, decoder_of, plan, task_cameras, uses_mae  # noqa: F401

SIZE_FILE = ROOT / "bench" / "repro_cpu.yaml"


def merged(base, extra):
    """``extra`` laid over ``base``, mappings merged key by key (as the CLI merges its configs)."""
    if isinstance(base, dict) and isinstance(extra, dict):
        return {**base, **{k: merged(base.get(k), v) for k, v in extra.items()}}
    return extra


def load_size_file(path: Path) -> dict:
    """A size file, laid over the ``base`` size file it names (relative to its folder), if any."""
    s = yaml.safe_load(path.read_text()) or {}
    base = s.pop("base", None)
    if base is None:
        return s
    base_path = path.parent / base
    if not base_path.is_file():
        raise SystemExit(f"reproduce: {path}: base {base!r} is not a file ({base_path})")
    return merged(load_size_file(base_path), s)


def size(task: str | None = None) -> dict:
    """The fixed CPU size (bench/repro_cpu.yaml): ``policy`` and ``mae`` overlays, ``eval``, ...

    ``per_task.<task>`` holds additions to those parts for one task's rows only (laid over them
    here), so a setting one task needs leaves every other task's stored rows current.
    """
    s = load_size_file(SIZE_FILE)
    extra = (s.pop("per_task", None) or {}).get(task) or {}
    for part, add in extra.items():
        s[part] = merged(s.get(part), add)
    return s


def without_budget(s: dict) -> dict:
    """Size ``s`` as its equal-epoch reference ran it: no budget, no folder of its own."""
    return {k: v for k, v in s.items() if k not in ("budget", "subdir")}


def reference_row(task: str, row: Row, s: dict) -> dict:
    """The equal-epoch row a wall-clock ``budget`` takes ``row``'s time per epoch from."""
    ref = Path(s["budget"]["reference"])
    path = (ref if ref.is_absolute() else ROOT / ref) / f"repro_{task}.json"
    stored = json.loads(path.read_text()).get("rows", {}) if path.exists() else {}
    r = stored.get(row.key)
    how = f"run it there first (bench/reproduce.py --task {task} --rows {row.key})"
    if r is None:
        raise SystemExit(
            f"reproduce: budget.wall_clock_s needs row {row.key!r} in {path} (its time per epoch); {how}"
        )
    if r.get("settings") != row_settings(row.method, row.views, without_budget(s), row.args):
        raise SystemExit(
            f"reproduce: row {row.key!r} of {path} ran with other settings than this size file's "
            f"(budget aside), so its time per epoch does not apply; {how}"
        )
    return r


def seconds_per_epoch(task: str, row: Row, s: dict, own: dict) -> float:
    """Row ``row``'s time per epoch for a wall-clock ``budget``: its equal-epoch run ``own``'s, or,
    with ``budget.time_from: <task>``, that task's run of the same row.

    A second task's time carries over only where the epoch is the same work: the same settings and
    the same optimizer steps per epoch (the same demonstrations' count and length, cameras, batch).
    It lets a task whose equal-epoch rows ran under uneven load borrow the times of one whose rows
    ran two side by side.
    """
    other = s["budget"].get("time_from")
    if not other or other == task:
        return own["train_wall_s"] / own["epochs"]
    ref = reference_row(other, row, s)
    there, here = ref["steps"] / ref["epochs"], own["steps"] / own["epochs"]
    if there != here:
        raise SystemExit(
            f"reproduce: budget.time_from {other!r}: row {row.key!r} takes {there:g} steps an epoch "
            f"there and {here:g} on {task!r}, so its time per epoch does not carry over; leave "
            "time_from out to use the task's own times"
        )
    return ref["train_wall_s"] / ref["epochs"]


def budget_epochs(per_epoch: float, s: dict) -> int:
    """The whole epochs nearest to the budget's seconds at ``per_epoch`` seconds an epoch."""
    return max(1, round(float(s["budget"]["wall_clock_s"]) / per_epoch))


def size_cameras(task: str, s: dict) -> list[str] | None:
    """The size file's ``cameras`` (another pair than the task's Table 1 cameras), checked; or None."""
    cams = s.get("cameras")
    if cams is None:
        return None
    from maeselect.sim.registry import task_class

    valid = list(task_class(task).cameras)
    if not isinstance(cams, list) or len(cams) < 2 or len(set(cams)) != len(cams) or set(cams) - set(valid):
        raise SystemExit(
            f"reproduce: {SIZE_FILE}: cameras {cams!r} must be two or more distinct cameras of "
            f"{task!r}: {', '.join(valid)}"
        )
    return [str(c) for c in cams]


def work_of(work_root: Path, task: str, s: dict) -> Path:
    """A task's folder of data, MV-MAE and runs: ``<root>/<task>``, or ``<root>/<task>_<cam>_<cam>``
    for a size with its own ``cameras`` (their demonstrations and MV-MAE are not the task's)."""
    cams = s.get("cameras")
    return work_root / (f"{task}_{'_'.join(cams)}" if cams else task)


def camera_args(s: dict) -> list[str]:
    """The data option that gives a fit a size's own ``cameras`` (none for the task's own pair)."""
    return [f"--data.init_args.cameras=[{','.join(s['cameras'])}]"] if s.get("cameras") else []


def home_of(work: Path, s: dict) -> Path:
    """Where a size's runs, evaluations and logs go: ``work`` or its ``subdir``."""
    return work / s["subdir"] if s.get("subdir") else work


def commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        )
        dirty = subprocess.run(
            # results written by the runs themselves do not make the code dirty
            ["git", "status", "--porcelain", "--", "maeselect", "configs", "bench", ":!bench/results"],
            cwd=ROOT,
            capture_output=True,
            text=True,
        ).stdout.strip()
        return out.stdout.strip() + ("+dirty" if dirty else "")
    except OSError:
        return "unknown"


def child_env(threads: int) -> dict:
    env = dict(os.environ)
    env.update(
        OMP_NUM_THREADS=str(threads),
        MKL_NUM_THREADS=str(threads),
        WANDB_MODE="offline",
        PYTHONWARNINGS="ignore",
    )
    return env


def run_logged(cmd: list[str], log: Path, cwd: Path, threads: int) -> float:
    """Run ``cmd`` in ``cwd`` with its output in ``log``; returns the wall time. Raises on failure."""
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with open(log, "w") as f:
        f.write("$ " + shlex.join(cmd) + "\n")
        f.flush()
        code = subprocess.run(
            cmd, cwd=cwd, stdout=f, stderr=subprocess.STDOUT, env=child_env(threads)
        ).returncode
    if code:
        tail = log.read_text().splitlines()[-15:]
        raise RuntimeError(f"{shlex.join(cmd[:4])} ... failed ({code}); log {log}:\n" + "\n".join(tail))
    return time.perf_counter() - t0


def overlay_file(work: Path, name: str, content: dict) -> Path:
    path = work / f"{name}.yaml"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(yaml.safe_dump(content, sort_keys=False))
    os.replace(tmp, path)
    return path


def policy_overlay(work: Path, s: dict, write: bool = False) -> Path:
    """Size ``s``'s policy overlay in the task folder ``work``, named by its content: two calls of
    other sizes on one task (a longer budget beside the table) then never read each other's, as
    they did when every size wrote ``policy_size.yaml`` (a 30-epoch row trained 10)."""
    name = f"policy_size_{digest(s['policy'])[:8]}"
    return overlay_file(work, name, s["policy"]) if write else work / f"{name}.yaml"


def collect(task: str, work: Path, s: dict, threads: int) -> dict:
    """Collect the demonstrations (``collect`` itself checks an existing folder's settings and extends
    or resumes it); ``already_present`` says the folder held them all before the call."""
    data = work / "data"
    present = collected(work, s)
    t = run_logged(
        [
            sys.executable,
            str(ROOT / "cli.py"),
            "collect",
            "--task",
            task,
            "--episodes",
            str(s["episodes"]),
            "--out",
            str(data),
            "--image-size",
            str(s["collect_image_size"]),
            "--workers",
            str(s["jobs"]),
            "--no-progress",
            *(["--cameras", ",".join(s["cameras"])] if s.get("cameras") else []),
        ],
        work / "logs" / "collect.txt",
        work,
        threads,
    )
    return {
        "data_dir": str(data),
        "collect_wall_s": round(t, 1),
        "already_present": present,
        "data_sha256": (d := data_digests(data, s["episodes"]))["all"],
        "data_parts_sha256": parts_of(d),
    }


def collected(work: Path, s: dict) -> bool:
    """Whether ``work/data`` holds all of size ``s``'s demonstrations, collected to the end."""
    meta = work / "data" / "meta.json"
    m = json.loads(meta.read_text()) if meta.exists() else {}
    return bool(m.get("complete")) and int(m.get("num_episodes", 0)) >= s["episodes"]


def present_data(work: Path, s: dict) -> str | None:
    """The digest of the demonstrations already collected in ``work`` (None before they are)."""
    return data_digest(work / "data", s["episodes"]) if collected(work, s) else None


def pretrain(
    task: str,
    work: Path,
    s: dict,
    threads: int,
    given: Path | None = None,
    data_sha: str = "",
    data_parts: dict | None = None,
) -> dict:
    """Stage 0 on the same demonstrations: the MV-MAE every MAE row loads. ``given``: a checkpoint
    exported by ``--export-mae`` (from another machine) to use instead of pretraining here. An
    interrupted stage 0 goes on from its last finished epoch; the record lists the parts."""
    ckpt = work / "runs" / "mae" / task / "last.ckpt"  # the config's dirpath, relative to ``work``
    record = work / "logs" / "mae.json"
    want = digest(s["mae"])
    if given is not None:
        return install_mae(given, ckpt, record, want, data_sha, data_parts, work / "data", s["episodes"])
    done = json.loads(record.read_text()) if record.exists() else {}
    then = done.get("data_sha256")
    if done.get("settings") == want and ckpt.exists():
        if not (then and data_sha and then != data_sha):
            # Records from before these digests were kept: stage 0 ran here, on the demonstrations here.
            done = {
                **done,
                "ckpt_sha256": file_sha256(ckpt),
                "weights_sha256": done.get("weights_sha256") or weights_sha256(ckpt),
                "data_sha256": then or data_sha,
            }
            atomic_json(record, done)
            return done
        # The folder was filled again with another collection: the MV-MAE on disk is of the old one.
        print(
            f"  the MV-MAE in {ckpt.parent} was pretrained on demonstrations {then[:8]}; "
            f"these are {data_sha[:8]}: pretraining again",
            flush=True,
        )
    overlay = overlay_file(work, "mae_size", s["mae"])
    logs = work / "runs" / "mae_logs"
    # An interrupted stage 0 of these settings on these demonstrations goes on from its last
    # epoch, as a row does; anything else there is stale and removed.
    last, attempt = begin_attempt(ckpt.parent, f"{want}:{data_sha}", None, logs=logs)
    t = run_logged(
        [
            sys.executable,
            str(ROOT / "cli.py"),
            "fit",
            "--config",
            str(ROOT / "configs" / "mae" / f"{task}.yaml"),
            "--config",
            str(ROOT / "configs" / "mae" / "cpu.yaml"),
            "--config",
            str(overlay),
            f"--data.init_args.data_dir={work / 'data'}",
            f"--data.init_args.episodes={s['episodes']}",
            *camera_args(s),
            *csv_logger(logs),
            *(["--ckpt_path", str(last)] if last else []),
        ],
        work / "logs" / "mae.txt",
        work,
        threads,
    )
    parts = attempt["parts"]
    if parts:
        merge_metrics(next(iter(sorted(logs.rglob("metrics.csv")))).parent, parts)
    (ckpt.parent / ATTEMPT).unlink()
    out = {
        "settings": want,
        "ckpt": str(ckpt),
        "ckpt_sha256": file_sha256(ckpt),
        "weights_sha256": weights_sha256(ckpt),
        "data_sha256": data_sha,
        "train_wall_s": round(t + sum(p["train_s"] for p in parts), 1),
        **({"resumed": parts} if parts else {}),
    }
    grids = sorted(logs.rglob("reconstruction_epoch*.png"))  # epoch-numbered: the last is the final MV-MAE's
    if grids:
        out["reconstruction_png"] = publish(grids[-1], f"repro_{task}_mae_reconstruction.png")
    atomic_json(record, out)
    return out


def publish(src: Path, name: str) -> str:
    """Copy a picture a run wrote under ``repro/`` (ignored by git) to ``bench/results/name``, whole
    or not at all; returns the path relative to the repository."""
    dst = RESULTS / name
    atomic_copy(src, dst)
    return str(dst.relative_to(ROOT)) if dst.is_relative_to(ROOT) else str(dst)


def fit_args(
    task: str,
    row: Row,
    work: Path,
    s: dict,
    mae_ckpt: str | None,
    epochs: int | None = None,
    seed: int | None = None,
    run_dir: Path | None = None,
) -> list[str]:
    """The ``cli.py fit`` command of ``row``; the size's overlay (:func:`policy_overlay`) must exist.
    ``epochs`` (a wall-clock budget's) replaces the size's max_epochs; ``seed`` (a training seed of
    ``--train-seeds``) the configs' ``seed_everything``; ``run_dir`` the row's run folder."""
    decoder_configs, extra = split_configs(row.args)  # a decoder config goes before the CPU overlay
    decoder = decoder_of(row.method, row.args)
    model: list[str] = []
    if not uses_mae(row) and s.get("resnet"):  # the ResNet rows: each decoder keeps its kind of tokens
        model.append("--model.init_args.resnet=" + json.dumps(s["resnet"][decoder]))
    if decoder == "diffusion" and s.get("diffusion"):
        model += [f"--model.init_args.decoder.init_args.{k}={v}" for k, v in s["diffusion"].items()]
    if row.views is None and s.get("selector"):  # MAE-Select and DP-Select
        model += [f"--model.init_args.selector.init_args.{k}={v}" for k, v in s["selector"].items()]
    configs = [f"configs/{task}_{row.method}.yaml", *decoder_configs, "configs/cpu.yaml"]
    return fit_command(
        [*configs, policy_overlay(work, s)],
        data_dir=work / "data",
        episodes=s["episodes"],
        cameras=s.get("cameras"),
        logger=csv_logger(run_dir or home_of(work, s) / "runs" / row.key),
        seed=seed,
        epochs=epochs,
        views=row.views,
        mae_ckpt=mae_ckpt if uses_mae(row) else None,
        extra=[*model, *extra],
    )


def steps_of(ckpt: Path) -> int:
    """Optimiser steps the run took (from its last checkpoint)."""
    return int(torch_load(ckpt).get("global_step", 0))


def final_val_l1s(run_dir: Path) -> dict[str, float]:
    """The last epoch's validation chunk L1s (physical units) of a run's CSV log: ``val/action_l1``
    under ``""`` and, for a policy that sees more than one camera, ``val/action_l1/<camera>`` under
    the camera's name.

    Reported next to the success rate because the two disagree: offline error does not rank the rows
    the way closed-loop success does. The per-camera values stay in the results file because the run
    folders under ``repro/`` do not travel with the repository.
    """
    import csv

    values: dict[str, float] = {}
    for log in sorted(run_dir.rglob("metrics.csv")):
        with open(log, newline="") as f:
            for rec in csv.DictReader(f):
                for k, v in rec.items():
                    if v and (k == "val/action_l1" or k.startswith("val/action_l1/")):
                        values[k.removeprefix("val/action_l1").lstrip("/")] = round(float(v), 5)
    return values


def val_l1_fields(run_dir: Path) -> dict:
    """A row's chunk-L1 fields: ``val_action_l1``, and ``val_action_l1_per_view`` where logged."""
    values = final_val_l1s(run_dir)
    per_view = {k: v for k, v in values.items() if k}
    return {"val_action_l1": values.get(""), **({"val_action_l1_per_view": per_view} if per_view else {})}


ATTEMPT = "attempt.json"  # in a row's run folder while it trains: what a resumed fit continues


def resumable(run_dir: Path, settings: str, mae_sha: str | None = None) -> tuple[Path, dict] | None:
    """The ``last.ckpt`` and attempt record of an interrupted fit of ``run_dir`` with these
    ``settings`` (and, for an MAE row, the MV-MAE ``mae_sha``), or None (no record, other settings,
    another MV-MAE, or no single checkpoint to go on from). A record that names no MV-MAE was
    written before they were recorded, on this machine: it is gone on from."""
    record = run_dir / ATTEMPT
    found = sorted(run_dir.rglob("last.ckpt"))
    if not record.exists() or len(found) != 1:
        return None
    attempt = json.loads(record.read_text())
    same = attempt.get("settings") == settings and attempt.get("mae") in (None, mae_sha)
    return (found[0], attempt) if same else None


def begin_attempt(
    run_dir: Path, settings: str, mae_sha: str | None, resume: bool = True, logs: Path | None = None
) -> tuple[Path | None, dict]:
    """Start a fit of ``run_dir``: the ``last.ckpt`` to go on from (None: from scratch) and the
    attempt record, written to ``run_dir``. An interrupted fit of the same ``settings`` and MV-MAE
    (see ``resumable``) is gone on from when ``resume``: the epochs it finished become a part, and
    its CSV log is set aside as ``metrics.part<k>.csv`` for ``merge_metrics``. Anything else in
    ``run_dir`` and ``logs`` (the CSV log's folder when it is not under ``run_dir``) is removed,
    since Lightning would version new files beside it."""
    logs = logs or run_dir
    interrupted = resumable(run_dir, settings, mae_sha) if resume and settings else None
    last: Path | None = None
    if interrupted is None:
        for stale in dict.fromkeys((run_dir, logs)):
            if stale.exists():
                shutil.rmtree(stale)
        attempt = {"settings": settings, "mae": mae_sha, "commit": commit(), "parts": []}
    else:
        last, attempt = interrupted
        log = next(iter(sorted(logs.rglob("metrics.csv"))), None)
        ran = last.stat().st_mtime - attempt["started"]
        if ran > 0:  # the fit that stopped finished an epoch: a part, until its last checkpoint
            state = torch_load(last)
            attempt["parts"].append(
                {
                    "epochs_done": int(state["epoch"]) + 1,  # Lightning stores the 0-based epoch
                    "steps": int(state.get("global_step", 0)),
                    "train_s": round(ran, 1),
                    "commit": attempt["commit_now"],
                }
            )
            if log is not None:
                log.rename(log.with_name(f"metrics.part{len(attempt['parts'])}.csv"))
        elif log is not None:  # it stopped within its first epoch: nothing of it is kept
            log.unlink()
    run_dir.mkdir(parents=True, exist_ok=True)
    attempt.update(started=time.time(), commit_now=commit())
    atomic_json(run_dir / ATTEMPT, attempt)
    return last, attempt


def merge_metrics(log_dir: Path, parts: list[dict]) -> None:
    """Put the interrupted fits' CSV rows (``metrics.part<k>.csv``: part k's epochs before its
    ``epochs_done``) in front of the last fit's ``metrics.csv`` in ``log_dir``, in order. Each
    part's rows of the epoch it did not finish are dropped, since the next fit ran that epoch
    again. Written to a temporary file, then renamed; the part files are removed."""
    import csv

    def rows(path: Path) -> list[dict]:
        if not path.exists():
            return []
        with open(path, newline="") as f:
            return list(csv.DictReader(f))

    befores = [log_dir / f"metrics.part{k}.csv" for k in range(1, len(parts) + 1)]
    merged = [
        r
        for before, part in zip(befores, parts, strict=True)
        for r in rows(before)
        if r.get("epoch", "") == "" or int(r["epoch"]) < part["epochs_done"]
    ]
    merged += rows(log_dir / "metrics.csv")
    keys = sorted({k for r in merged for k in r})
    tmp = log_dir / f"metrics.csv.{os.getpid()}.tmp"
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(merged)
    os.replace(tmp, log_dir / "metrics.csv")
    for before in befores:
        before.unlink(missing_ok=True)


def run_name(row: Row, seed: int | None) -> str:
    """A row's run, evaluation and log name at training ``seed``: the row's key for the configs' own
    seed (0, where every row trained before ``--train-seeds`` lies), ``<key>.seed<s>`` otherwise."""
    return row.key if not seed else f"{row.key}.seed{seed}"


def episode_field(eval_dir: Path, field: str, cast=bool) -> list | None:
    """One field of each evaluated episode, in seed order, from ``eval_dir/episodes.jsonl`` (what
    ``cli.py eval`` appends as episodes end); None where the file is not there."""
    from maeselect.eval.rollout import EPISODES_FILE

    path = eval_dir / EPISODES_FILE
    if not path.exists():
        return None
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    episodes = {int(r["seed"]): cast(r[field]) for r in records if "seed" in r and field in r}
    return [episodes[k] for k in sorted(episodes)]


def episode_outcomes(eval_dir: Path) -> list[bool] | None:
    """Each evaluated episode's success, in seed order."""
    return episode_field(eval_dir, "success", bool)


def episode_stages(eval_dir: Path) -> list[int] | None:
    """Each evaluated episode's highest stage reached (``max_reward``: 0 none, k the k-th of the
    task's stages), in seed order."""
    return episode_field(eval_dir, "max_reward", int)


def evaluate(
    ckpt: Path, out: Path, log: Path, work: Path, threads: int, episodes: int, seed: int, ev: dict, view=None
) -> tuple[dict, float]:
    """``cli.py eval`` of ``ckpt`` on ``episodes`` seeds from ``seed`` into ``out``: its report (with
    ``outcomes``, each episode's success) and its wall time."""
    wall = run_logged(
        [
            sys.executable,
            str(ROOT / "cli.py"),
            "eval",
            "--ckpt_path",
            str(ckpt),
            "--episodes",
            str(episodes),
            "--seed",
            str(seed),
            "--out",
            str(out),
            "--no-progress",
            "--fresh",
            "--device",
            str(ev.get("device", "cpu")),
            *(["--views", view] if view else []),
        ],
        log,
        work,
        threads,
    )
    report = json.loads((out / "eval.json").read_text())
    return {**report, "outcomes": episode_outcomes(out), "stages": episode_stages(out)}, wall


def validation_seeds(s: dict) -> tuple[int, int] | None:
    """The validation seeds of size ``s`` (``eval.validation_seed``, ``eval.validation_episodes``,
    default as many as the test episodes), on which the best fixed camera is chosen; None if none."""
    ev = s["eval"]
    if ev.get("validation_seed") is None:
        return None
    first, n = int(ev["validation_seed"]), int(ev.get("validation_episodes", ev["episodes"]))
    test = range(int(ev["seed"]), int(ev["seed"]) + int(ev["episodes"]))
    if set(range(first, first + n)) & set(test):
        raise SystemExit(
            f"reproduce: {SIZE_FILE}: eval.validation_seed {first} (x{n}) overlaps the test seeds "
            f"{test.start}-{test.stop - 1}; choose seeds apart from them (e.g. 200000)"
        )
    return first, n


def run_row(
    task: str,
    row: Row,
    work: Path,
    s: dict,
    mae: dict | None,
    threads: int,
    epochs: int | None = None,
    settings: str = "",
    resume: bool = True,
    seed: int | None = None,
) -> dict:
    """Train, evaluate and describe one row at one training ``seed`` (None: the configs' own). An
    interrupted fit of the same ``settings`` (its run folder's attempt record says which) goes on
    from its ``last.ckpt`` when ``resume``; the row then records each resumed part under
    ``resumed``. Fixed-view rows are evaluated on the size's validation seeds too, if it has them."""
    home = home_of(work, s)
    name = run_name(row, seed)
    run_dir = home / "runs" / name
    mae_sha = mae.get("ckpt_sha256") if mae and uses_mae(row) else None
    last, attempt = begin_attempt(run_dir, settings, mae_sha, resume)
    started_at = attempt["commit"]  # the code that started this row (HEAD may move while it runs)
    cmd = fit_args(task, row, work, s, mae["ckpt"] if mae else None, epochs, seed, run_dir)
    go_on = ["--ckpt_path", str(last)] if last else []
    train_s = run_logged(cmd + go_on, home / "logs" / f"{name}.fit.txt", work, threads)
    train_s += sum(p["train_s"] for p in attempt["parts"])
    found = sorted(run_dir.rglob("last.ckpt"))
    if len(found) != 1:
        raise RuntimeError(f"{name}: expected one last.ckpt under {run_dir}, found {found}")
    ckpt = found[0]
    if attempt["parts"]:
        merge_metrics(ckpt.parent.parent, attempt["parts"])
    steps, epochs = steps_of(ckpt), epochs or s["policy"]["trainer"]["max_epochs"]
    ev = s["eval"]
    eval_s, reports = 0.0, {}
    for view in row.evals or (None,):
        out_name = name if view is None else f"{name}@{view}"
        reports[view], wall = evaluate(
            ckpt, home / "eval" / out_name, home / "logs" / f"{out_name}.eval.txt", work, threads,
            ev["episodes"], ev["seed"], ev, view,
        )  # fmt: skip
        eval_s += wall
    validation = None
    if row.views is not None and (val := validation_seeds(s)):
        validation, wall = evaluate(
            ckpt, home / "eval" / f"{name}.val", home / "logs" / f"{name}.val.eval.txt", work, threads,
            val[1], val[0], ev,
        )  # fmt: skip
        eval_s += wall
    # Only now is the attempt over: a row cut during its evaluation goes on from its last epoch
    # (a fit with nothing left to train), not from epoch 0.
    (run_dir / ATTEMPT).unlink()
    out = home / "eval" / name
    report = next(iter(reports.values()))
    vc = report["view_counts"]
    pictures = {}
    if row.views is None and not seed and (out / "views.png").exists():  # the chosen views, with the results
        pictures["views_png"] = publish(out / "views.png", f"repro_{task}_{row.key}_views.png")
    return {
        **pictures,
        "table": row.table,
        "label": row.label,
        "column": row.column,
        "method": row.method,
        "views": list(row.views) if row.views else "select",
        "extra_args": list(row.args),
        "seed": seed_of(row, seed),
        **summary(report),
        "outcomes": report["outcomes"],
        "stages": report["stages"],
        "view_counts": {"overall": vc["overall"], "per_stage": vc.get("per_stage")},
        "train_wall_s": round(train_s, 1),
        "eval_wall_s": round(eval_s, 1),
        "steps": steps,
        "epochs": epochs,
        **({"budget_s": s["budget"]["wall_clock_s"]} if s.get("budget") else {}),
        **val_l1_fields(run_dir),
        "threads": threads,
        "eval_seeds": [ev["seed"], ev["seed"] + ev["episodes"] - 1],
        **(
            {"view_evals": {v: {**summary(r), "outcomes": r["outcomes"]} for v, r in reports.items()}}
            if row.evals
            else {}
        ),  # fmt: skip
        **(
            {
                "validation": {
                    **summary(validation),
                    "outcomes": validation["outcomes"],
                    "stages": validation["stages"],
                    "eval_seeds": [val[0], val[0] + val[1] - 1],
                }
            }
            if validation
            else {}
        ),  # fmt: skip
        "command": shlex.join(["python", *[a.replace(str(ROOT) + "/", "") for a in cmd[1:]]]),
        # Which MV-MAE the row loaded: pretraining it again (a new checkout) keeps its settings but
        # not its weights, and that alone moved a row by 10 of 50 placements.
        **({"mae_ckpt_sha256": file_sha256(Path(mae["ckpt"]))} if mae and uses_mae(row) else {}),
        "commit": started_at,
        # A fit that went on from its end-of-epoch checkpoint trains as an unbroken one would
        # (docs/reliability.md); the record still says where it broke and what each part cost.
        **({"resumed": attempt["parts"]} if attempt["parts"] else {}),
        "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def seed_of(row: Row, seed: int | None) -> int:
    """The training seed a row's fit ran with: ``seed``, else a ``--seed_everything`` among its args
    (the ``seeds`` table's rows), else the configs' own (``seed_everything: 0`` in every config)."""
    if seed is not None:
        return seed
    given = [a.split("=", 1)[1] for a in row.args if a.startswith("--seed_everything=")]
    return int(given[-1]) if given else 0


POOLED = ("train_seeds", "per_seed", "successes", "n_episodes", "success_rate", "ci95")
"""A row's fields pooled over its training seeds (:func:`maeselect.eval.stats.pool`)."""
ROW_FIELDS = ("table", "label", "column", "method", "views", "extra_args", "settings", "data_sha256")
"""A row's fields that every seed's run shares (not repeated under ``seed_runs``)."""


def seed_runs(r: dict) -> list[dict]:
    """Each training seed's own record of stored row ``r``: its ``seed_runs``, or, for a row trained
    once, the row itself with its one seed and outcomes."""
    if r.get("seed_runs"):
        return [{**{k: r[k] for k in ROW_FIELDS if k in r}, **run} for run in r["seed_runs"]]
    one = (r.get("per_seed") or [{}])[0]
    # Trained once, its pooled figures are its own.
    rest = {k: v for k, v in r.items() if k not in ("train_seeds", "per_seed")}
    return [{**rest, "seed": one.get("seed", 0), **{k: one.get(k) for k in ("outcomes", "stages")}}]


def pooled(runs: list[dict]) -> dict:
    """:func:`maeselect.eval.stats.pool` of each seed's evaluation, with the stages reached averaged
    over every episode of every seed."""
    from maeselect.eval.stats import pool

    # Each episode's highest stage rides along where the run recorded it (rows before it did not).
    out = pool([{**{k: run[k] for k in ("seed", "successes", "n_episodes")}, "outcomes": run.get("outcomes"),
                 **({"stages": run["stages"]} if run.get("stages") is not None else {})}
                for run in runs])  # fmt: skip
    n = sum(run["n_episodes"] for run in runs)
    stages = runs[0]["stage_fractions"]
    out["stage_fractions"] = {
        k: sum(run["stage_fractions"][k] * run["n_episodes"] for run in runs) / n for k in stages
    }
    return out


def merge_seed(old: dict | None, res: dict) -> dict:
    """Row record ``old`` with training seed ``res["seed"]``'s run ``res`` added (or replaced): the
    pooled figures over every seed beside ``per_seed``; the lowest seed's run gives the rest (its
    command, times, chunk L1, views chosen). A stored row of other settings or demonstrations is
    replaced, not pooled with."""
    same = old is not None and all(old.get(k) == res.get(k) for k in ("settings", "data_sha256"))
    same = same and old.get("mae_ckpt_sha256") == res.get("mae_ckpt_sha256")
    runs = {run["seed"]: run for run in (seed_runs(old) if same else [])}
    runs[res["seed"]] = res
    ordered = [runs[k] for k in sorted(runs)]
    out = {k: v for k, v in ordered[0].items() if k not in ("seed", "outcomes", "stages")}
    out.update(pooled(ordered))
    if ordered[0].get("view_evals"):
        out["view_evals"] = {
            v: pooled([{**run["view_evals"][v], "seed": run["seed"]} for run in ordered])
            for v in ordered[0]["view_evals"]
        }
    if all(run.get("validation") for run in ordered):
        out["validation"] = {
            **pooled([{**run["validation"], "seed": run["seed"]} for run in ordered]),
            "eval_seeds": ordered[0]["validation"]["eval_seeds"],
        }
    if len(ordered) > 1:
        out["seed_runs"] = [{k: v for k, v in run.items() if k not in ROW_FIELDS} for run in ordered]
    return out


def give_rows_seeds(results: dict) -> bool:
    """Rows stored before training seeds were recorded get ``train_seeds`` and ``per_seed``: the one
    seed they trained with (:func:`seed_of_record`), their own figures, and ``outcomes`` from the
    run's episodes.jsonl where it is still on this machine, else null. True if any row changed."""
    changed = False
    for r in results.get("rows", {}).values():
        if "per_seed" in r:
            continue
        seed = seed_of_record(r)
        one = {"seed": seed, "successes": r["successes"], "n_episodes": r["n_episodes"], "outcomes": None}
        r.update(train_seeds=[seed], per_seed=[one])
        changed = True
    return changed


def seed_of_record(r: dict) -> int:
    """The training seed of a stored row trained once: a ``--seed_everything`` in its ``extra_args``
    or its ``command`` (the seeds table's rows), else the configs' ``seed_everything: 0``."""
    args = [*r.get("extra_args", ()), *shlex.split(r.get("command", ""))]
    given = [a.split("=", 1)[1] for a in args if a.startswith("--seed_everything=")]
    return int(given[-1]) if given else 0


def mark_chosen_on_validation(results: dict) -> set[str]:
    """Mark the best fixed-view row of each table on the validation seeds ``chosen_on_validation``
    (ties: the first in the file) and compare each selecting row of that table with it on the test
    seeds (``results["compare"]``, a paired bootstrap where both have per-episode outcomes). The
    test seeds never choose. Returns the keys of the rows whose mark changed."""
    from maeselect.eval.stats import paired_bootstrap_diff

    rows, changed = results.get("rows", {}), set()
    size = results.get("size") or {}
    current = {k: r for k, r in rows.items() if row_is_current(r, size)} if size else {}
    compare = {}
    for table in dict.fromkeys(r["table"] for r in current.values()):
        fixed = [(k, r) for k, r in current.items() if r["table"] == table and r.get("validation")]
        best = max(fixed, key=lambda kr: kr[1]["validation"]["success_rate"], default=(None, None))[0]
        for k, r in fixed:
            if r.get("chosen_on_validation") != (k == best):
                r["chosen_on_validation"] = k == best
                changed.add(k)
        if best is None:
            continue
        b = {e["seed"]: e["outcomes"] for e in current[best]["per_seed"]}
        for k, r in current.items():
            if r["table"] != table or r["views"] != "select":
                continue
            a = {e["seed"]: e["outcomes"] for e in r.get("per_seed") or []}
            both = a and all(o is not None for o in (*a.values(), *b.values()))
            compare[k] = {"against": best, **(paired_bootstrap_diff(a, b) if both else {"diff": None})}
    if compare or "compare" in results:
        results["compare"] = compare
    return changed


def summary(report: dict) -> dict:
    """The figures of one evaluation that a table cell needs."""
    keys = ("successes", "n_episodes", "success_rate", "ci95", "stage_fractions")
    return {k: report[k] for k in keys}


@contextmanager
def locked(path: Path):
    """An exclusive lock on ``path`` (a lock file) between reproduce calls on this machine."""
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def save_results(path: Path, results: dict, mine: set[str]) -> None:
    """Write ``results`` atomically without losing rows another reproduce call of the same task
    stored meanwhile (calls with other ``--rows`` may run side by side): under a lock, the file's
    rows are kept except the keys in ``mine`` (this call's); ``results["rows"]`` becomes the union."""
    with locked(path.with_name(path.name + ".lock")):
        disk = json.loads(path.read_text()).get("rows", {}) if path.exists() else {}
        ours = results["rows"]
        results["rows"] = {**disk, **{k: r for k, r in ours.items() if k in mine or k not in disk}}
        atomic_json(path, results)


def reproduce(
    task: str,
    tables: list[str],
    work_root: Path,
    only: list[str] | None,
    fresh: bool,
    mae_from: Path | None = None,
    train_seeds: list[int] | None = None,
) -> Path:
    s = size(task)
    p = plan(task, tables, size_cameras(task, s))
    rows = [r for r in p.rows if not only or r.key in only]
    if train_seeds:
        fixed = [r.key for r in rows if any(a.startswith("--seed_everything=") for a in r.args)]
        if fixed:
            raise SystemExit(
                f"reproduce: --train-seeds: rows {fixed} set their own --seed_everything (the seeds table); "
                "leave them out (--rows) or leave out --train-seeds"
            )
    validation_seeds(s)  # a size whose validation seeds overlap the test seeds stops here
    if only and len(rows) != len(only):
        unknown = sorted(set(only) - {r.key for r in p.rows})
        raise SystemExit(f"reproduce: unknown --rows {unknown}; rows of {tables}: {[r.key for r in p.rows]}")
    work = work_of(work_root, task, s)
    work.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"repro_{task}.json"
    results = json.loads(path.read_text()) if path.exists() and not fresh else {}
    if results.get("cameras") not in (None, p.cameras):  # one table, one pair of cameras
        raise SystemExit(
            f"reproduce: {path} holds rows on cameras {results['cameras']}, this size file's are "
            f"{p.cameras}; give their rows a results folder of their own (--results)"
        )
    migrated = give_rows_own_settings(results)
    migrated = give_rows_seeds(results) or migrated
    results.update(
        task=task,
        cameras=p.cameras,
        size=s,
        size_file=SIZE_FILE.name,
        host=f"{platform.node()} ({os.cpu_count()} cores)",
    )
    results.setdefault("rows", {})
    results.pop("settings", None)  # the file-wide digest: rows now carry their own (row_settings)
    # rows this call changes: the migrated and filled-in ones now, then the ones it runs
    mine = set(results["rows"]) if migrated else set()
    for key, r in results["rows"].items():  # rows finished before these columns existed
        if "val_action_l1" in r and "val_action_l1_per_view" in r:
            continue
        run_dir = home_of(work, s) / "runs" / key
        got = val_l1_fields(run_dir)
        if got["val_action_l1"] is None or all(r.get(k) == v for k, v in got.items()):
            continue  # no log, or nothing new in it: no checkpoint to open
        ckpts = sorted(run_dir.rglob("last.ckpt"))
        if len(ckpts) == 1 and steps_of(ckpts[0]) == r.get("steps"):  # this row's own run
            r.update(got)
            mine.add(key)

    # Under a wall-clock budget: each row's equal-epoch reference and the epochs it gives the row.
    refs: dict[str, dict] = {}
    epochs: dict[str, int] = {}
    if s.get("budget"):
        refs = {r.key: reference_row(task, r, s) for r in rows}
        epochs = {r.key: budget_epochs(seconds_per_epoch(task, r, s, refs[r.key]), s) for r in rows}

    def wanted(r: Row) -> str:
        return row_settings(r.method, r.views, s, r.args, epochs.get(r.key))

    data_now = present_data(work, s)
    stale_data = [r.key for r in rows if on_other_data(results["rows"].get(r.key, {}), data_now)]
    if stale_data:
        again = ", ".join(stale_data)
        print(f"{task}: the demonstrations are now {data_now}; run again on them: {again}", flush=True)
    mae_now = file_sha256(mae_from) if mae_from and mae_from.is_file() else current_mae(results.get("mae"))
    stale_mae = [r.key for r in rows if uses_mae(r) and on_other_mae(results["rows"].get(r.key, {}), mae_now)]
    if stale_mae:
        print(f"{task}: the MV-MAE is now {mae_now}; run again on it: {', '.join(stale_mae)}", flush=True)

    def seeds_done(r: Row) -> set[int]:
        """The training seeds of row ``r`` stored with its wanted settings (none if it is stale)."""
        stored = results["rows"].get(r.key, {})
        if stored.get("settings") != wanted(r) or r.key in stale_mae + stale_data:
            return set()
        return set(stored.get("train_seeds") or [seed_of(r, None)])

    todo = [r for r in rows if not seeds_done(r)] if not train_seeds else []
    for r in list(todo):  # a budget that gives a row its reference's epochs: that run is the row
        ref = refs.get(r.key)
        if ref is not None and ref["epochs"] == epochs[r.key]:
            results["rows"][r.key] = {
                **ref,
                "budget_s": s["budget"]["wall_clock_s"],
                "settings": wanted(r),
                "reused": True,
            }
            mine.add(r.key)
            todo.remove(r)
    # Longest first (MAE-Select trains two chunks and the selector; two views cost more than one):
    # with rows side by side this finishes the table soonest, and the longest row is never left last.
    todo.sort(key=lambda r: (r.views is not None, -len(r.views or ())))
    # (row, training seed) pairs: each seed trains, resumes and is stored on its own.
    runs = [(r, None) for r in todo]
    if train_seeds:
        runs = [(r, seed) for r in rows for seed in train_seeds if seed not in seeds_done(r)]
        runs.sort(key=lambda rs: (rs[0].views is not None, -len(rs[0].views or ()), rs[1]))
        todo = list(dict.fromkeys(r for r, _ in runs))
    jobs, threads = s["jobs"], max(1, (os.cpu_count() or 1) // s["jobs"])
    print(
        f"{task}: {len(rows) - len(todo)} of {len(rows)} rows done; {len(todo)} to run, {jobs} at a time "
        f"({threads} thread(s) each); work in {work}",
        flush=True,
    )
    if fresh:  # the only write that drops stored rows
        atomic_json(path, results)
    if todo:
        # One call at a time collects and pretrains; a second call started meanwhile waits, then
        # finds both done. The overlay is written before rows run: no child reads it half-written.
        with locked(work / "prepare.lock"):
            if path.exists():  # what a call that held the lock before this one recorded
                stored = json.loads(path.read_text())
                results.update({k: stored[k] for k in ("collect", "mae") if k in stored})
            policy_overlay(work, s, write=True)
            got = collect(task, work, s, threads * jobs)
            # keep the wall time of the call that collected, not of a later one that found the data
            kept = results.get("collect", {})
            same = kept.get("data_dir") == got["data_dir"] and kept.get("data_sha256") == got["data_sha256"]
            if not (got["already_present"] and same):
                results["collect"] = got
            if any(uses_mae(r) for r in todo):
                results["mae"] = pretrain(
                    task, work, s, threads * jobs, mae_from, got["data_sha256"], got.get("data_parts_sha256")
                )
            save_results(path, results, mine)
    elif mine:
        save_results(path, results, mine)
    t_start = time.perf_counter()

    lock = threading.Lock()  # rows finish on worker threads: one writer of the JSON and stdout at a time

    def say(text: str) -> None:
        with lock:
            print(text, flush=True)

    finished: list[str] = []  # rows of ``todo`` done so far

    def one(rs: tuple[Row, int | None]) -> None:
        r, seed = rs
        t0 = time.perf_counter()
        say(f"  start {run_name(r, seed)}")
        res = run_row(
            task, r, work, s, results.get("mae"), threads, epochs.get(r.key), wanted(r), not fresh, seed
        )
        res["settings"] = wanted(r)
        res["data_sha256"] = results["collect"]["data_sha256"]  # the demonstrations it was trained on
        with lock:
            results["rows"][r.key] = merge_seed(results["rows"].get(r.key), res)
            mine.update({r.key} | mark_chosen_on_validation(results))
            save_results(path, results, mine)
            finished.append(r.key)
            done = len(finished)
        # wall time per finished row (rows side by side included) times the rows left
        left = (time.perf_counter() - t_start) / done * (len(runs) - done)
        evals = res.get("view_evals") or {"": res}  # a view-agnostic row: each camera's score
        score = ", ".join(f"{v} {e['successes']}/{e['n_episodes']}".strip() for v, e in evals.items())
        say(
            f"  done  {run_name(r, seed)}: {score} in {time.perf_counter() - t0:.0f} s "
            f"({done}/{len(runs)}; about {left / 60:.0f} min left)"
        )

    with ThreadPoolExecutor(jobs) as pool:
        for f in [pool.submit(one, rs) for rs in runs]:
            f.result()
    return path


def train_seeds(text: str) -> list[int]:
    """``--train-seeds 0,1,2`` as distinct non-negative integers, in order."""
    try:
        seeds = [int(x) for x in text.split(",")]
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise SystemExit(
            f"reproduce: --train-seeds {text!r}: give distinct non-negative integers, e.g. 0,1,2"
        )
    return seeds


def main(argv: list[str] | None = None) -> int:
    global SIZE_FILE, RESULTS
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", help="the task (configs/<task>_mae_select.yaml must exist)")
    ap.add_argument("--tables", default="table1", help=f"comma-separated: {', '.join(TABLES)}")
    ap.add_argument("--rows", help="only these row keys (comma-separated), e.g. dp_top,dp_left")
    ap.add_argument("--work", default=str(ROOT / "repro"), help="folder of data, runs and evaluations")
    ap.add_argument("--fresh", action="store_true", help="forget this task's earlier results")
    ap.add_argument("--report", action="store_true", help="only rebuild BENCHMARKS.md")
    ap.add_argument("--benchmarks", default=str(ROOT / "BENCHMARKS.md"), help="the Markdown file written")
    ap.add_argument("--size", default=None, help="the size file (default bench/repro_cpu.yaml)")
    ap.add_argument(
        "--results",
        default=None,
        help="folder of this call's results (default bench/results); BENCHMARKS.md is still built from "
        "bench/results, with the tables of its subfolders",
    )
    ap.add_argument(
        "--mae-ckpt",
        default=None,
        help="use this MV-MAE (written by --export-mae, on any machine) instead of pretraining here, so "
        "that rows trained on several machines share one MV-MAE",
    )
    ap.add_argument(
        "--export-mae", default=None, help="write the task's MV-MAE (and its .json) to this file, then stop"
    )
    ap.add_argument(
        "--train-seeds",
        default=None,
        help="comma-separated training seeds, e.g. 0,1,2: each row trains once per seed (--seed_everything) "
        "and its record pools them; seeds already stored are not run again",
    )
    a = ap.parse_args(argv)
    report_from = RESULTS  # the report reads the main results (a --results folder is one of its parts)
    size_from = SIZE_FILE
    if a.size:
        if not Path(a.size).is_file():
            ap.error(f"--size {a.size}: no such file (a size file like bench/repro_cpu.yaml)")
        SIZE_FILE = Path(a.size).resolve()
    if a.results:
        RESULTS = Path(a.results).resolve()
        RESULTS.mkdir(parents=True, exist_ok=True)
    try:
        if not a.report:
            if not a.task:
                ap.error("--task is required (or --report)")
            if a.export_mae:
                s = size(a.task)
                export_mae(work_of(Path(a.work), a.task, s), Path(a.export_mae), s["episodes"])
                return 0
            path = reproduce(
                a.task,
                a.tables.split(","),
                Path(a.work),
                a.rows.split(",") if a.rows else None,
                a.fresh,
                Path(a.mae_ckpt).resolve() if a.mae_ckpt else None,
                train_seeds(a.train_seeds) if a.train_seeds else None,
            )
            print(f"results: {path}")
    finally:  # an error must not leave the next in-process call with this call's folder and size
        RESULTS, SIZE_FILE = report_from, size_from
    print(f"wrote {benchmarks.write_benchmarks(Path(a.benchmarks), RESULTS)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
