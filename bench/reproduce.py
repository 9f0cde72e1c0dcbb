"""CPU-scale reproduction of the paper's comparison (Tables 1-3), written to BENCHMARKS.md.

For one task it runs every row of a table on the same data and budget, then evaluates each on the
same fixed seeds:

- ``table1``: Diffusion Policy and MAE-Diffusion on each of the task's two cameras and on both,
  and MAE-Select (trained on both, one camera a chunk at test time);
- ``table2``: the same with the ACT decoder (ACT, MAE-ACT, MAE-Select with ACT);
- ``table3``: MAE-Encoder (the MV-MAE encoder's features only) on each camera and both; its
  MAE-Diffusion rows are those of ``table1`` (the same run, trained once);
- ``anticollapse`` / ``anticollapse_act``: MAE-Select (diffusion / ACT decoder) with each of the
  selector's anti-collapse options, each a separately labelled row.
- ``selection`` (issue 18): the view-agnostic policy (MAE-Select with the selector never switched
  on, evaluated on each camera; also with one decoder per camera), and MAE-Select with each
  selector objective: the counterfactual comparison (theta on the chosen camera, on every camera,
  or with one decoder per camera) and the straight-through estimator in context space.
- ``fast`` (issue 19): the same rows, MAE-Diffusion on each camera and the paper's MAE-Select on the
  frozen-MV-MAE path (``FAST``), for the side-by-side check against the paper's path.

Every row is a configuration of the same experiment configs (``configs/<task>_<method>.yaml``) plus
``configs/cpu.yaml`` plus this benchmark's fixed CPU size (``bench/repro_cpu.yaml``: image size,
chunk, batch and epochs, and the parts only some rows read: each decoder's ResNet, the diffusion
decoder's settings, the selector, and ``per_task`` additions read by one task's rows; chosen on the
baselines before MAE-Select ran, see BENCHMARKS.md). MV-MAE
rows load one MV-MAE pretrained on the same demonstrations (stage 0, ``configs/mae/<task>.yaml``
plus ``configs/mae/cpu.yaml`` plus the pretraining part of the same file).

Results go to ``bench/results/repro_<task>.json`` after every row (atomically), so an interrupted
run resumes where it stopped; a row whose settings changed is run again, and so is an MAE row
trained on another MV-MAE than the task's checkpoint on disk (pretraining is not bitwise repeatable
across machines, and one table's MAE rows must share one MV-MAE; the report flags such a row until
then). A row whose fit was
interrupted goes on from its last finished epoch (``last.ckpt``; the row's record lists the parts
under ``resumed``), unless ``--fresh``; so does an interrupted MV-MAE pretraining with the same
settings and demonstrations. Calls with other ``--rows``
of the same task may run side by side (one collects and pretrains while the others wait; none
loses another's rows). ``BENCHMARKS.md`` is
rebuilt from every ``repro_*.json`` at the end (or alone with ``--report``).

    .venv/bin/python bench/reproduce.py --task box_in_cabinet --tables table1      # ~1.5 h, 2 cores
    .venv/bin/python bench/reproduce.py --task phone_on_base --tables table2
    .venv/bin/python bench/reproduce.py --report                                   # BENCHMARKS.md only

Training runs go to ``repro/`` (ignored by git): ``repro/<task>/runs/<row>``, evaluations to
``repro/<task>/eval/<row>`` (eval.json, episodes.jsonl, views.png), logs next to them.

**Equal wall-clock tables** (issue 18). A size file may name a ``base`` size file it extends and a
``budget``: ``{wall_clock_s: W, reference: <results folder>}``. Each row then trains for the whole
epochs nearest to W seconds at its own time per epoch, read from the same row of the reference
(equal-epoch) results, which must have the same settings but the epochs: the budget is measured on
this machine, and a rerun trains the same steps however busy the machine is. ``time_from: <task>``
in the budget takes the times per epoch from another task's equal-epoch rows instead, where each
row's epoch is the same work (same settings and steps per epoch; checked). A row whose epochs
come out equal to its reference row's is that row, reused. ``subdir`` keeps such runs apart from the
equal-epoch ones (``repro/<task>/<subdir>/runs/<row>``; the demonstrations and the MV-MAE are
shared). BENCHMARKS.md shows every subfolder of the report's results folder as its own tables (a
budget folder as an equal wall-clock table, any other, e.g. ``bench/results/epochs16``, as the same
rows at its size):

    .venv/bin/python bench/reproduce.py --task box_in_bin_disturbance --tables table1,selection \
        --size bench/repro_cpu_wallclock.yaml --results bench/results/wallclock

**Another camera pair.** A size file's ``cameras: [top, wrist]`` runs every row on those cameras
instead of the task's Table 1 pair: its own demonstrations and MV-MAE in ``repro/<task>_top_wrist``,
its rows' settings digests include the cameras, and a results file holding another pair's rows is
refused (give the pair its own ``--results`` folder):

    .venv/bin/python bench/reproduce.py --task box_in_cabinet --tables table1,selection \
        --size bench/repro_cpu_16ep_top_wrist.yaml --results bench/results/top_wrist
"""

from __future__ import annotations

import argparse
import fcntl
import hashlib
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
from dataclasses import dataclass, field, replace
from pathlib import Path

import yaml

from bench.fit import csv_logger, fit_command, split_configs
from bench.jsonio import atomic_json

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
SIZE_FILE = ROOT / "bench" / "repro_cpu.yaml"
TABLES = ("table1", "table2", "table3", "anticollapse", "anticollapse_act", "selection", "fast", "seeds")
FAST = (
    "--model.init_args.freeze_mae=true",
    "--model.init_args.context_cache=true",
    "--data.init_args.random_crop=false",
)
"""The frozen-MV-MAE fast path (issue 19): contexts under no_grad, no L_MAE, each frame's context
computed once (so one fixed crop per frame)."""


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


def task_cameras(task: str) -> list[str]:
    """The policy cameras of ``task``, from its MAE-Select config (the two of Table 1)."""
    path = ROOT / "configs" / f"{task}_mae_select.yaml"
    if not path.exists():
        have = sorted(
            p.name[: -len("_mae_select.yaml")] for p in (ROOT / "configs").glob("*_mae_select.yaml")
        )
        raise SystemExit(f"reproduce: no config {path.name} for task {task!r}; tasks: {', '.join(have)}")
    return list(yaml.safe_load(path.read_text())["data"]["init_args"]["cameras"])


def fixed_rows(table: str, method: str, label: str, cameras: list[str], args=()) -> list[Row]:
    rows = [Row(f"{method}_{c}", table, method, label, (c,), tuple(args), c) for c in cameras]
    rows.append(Row(f"{method}_both", table, method, label, tuple(cameras), tuple(args), "both"))
    return rows


def plan(task: str, tables: list[str], cameras: list[str] | None = None) -> Plan:
    """The rows of ``tables`` for ``task``, on its Table 1 cameras or on ``cameras``."""
    cams = list(cameras) if cameras else task_cameras(task)
    p = Plan(task, cams)
    act = ("--config", "configs/decoders/act.yaml")
    for table in tables:
        if table == "table1":
            p.rows += fixed_rows(table, "dp", "Diffusion Policy", cams)
            p.rows += fixed_rows(table, "mae_diffusion", "MAE-Diffusion", cams)
            p.rows.append(Row("mae_select", table, "mae_select", "MAE-Select", None, (), "select"))
        elif table == "table2":
            p.rows += fixed_rows(table, "act", "ACT", cams)
            p.rows += fixed_rows(table, "mae_act", "MAE-ACT", cams)
            p.rows.append(Row("mae_select_act", table, "mae_select", "MAE-Select (ACT)", None, act, "select"))
        elif table == "table3":
            p.rows += fixed_rows(table, "mae_encoder", "MAE-Encoder", cams)
            p.rows += fixed_rows("table1", "mae_diffusion", "MAE-Diffusion", cams)
        elif table in ("anticollapse", "anticollapse_act"):
            m = "--model.init_args."
            dec, suffix, name = (
                (act, "_act", "MAE-Select (ACT)") if table.endswith("_act") else ((), "", "MAE-Select")
            )
            for key, label, opt in (
                ("gumbel", "+ Gumbel noise", (f"{m}gumbel=true",)),
                ("eps", "+ epsilon-random view (0.1)", (f"{m}epsilon=0.1",)),
                ("entropy", "+ usage-entropy bonus (0.1)", (f"{m}entropy_weight=0.1",)),
                ("balance", "+ load-balance loss (0.1)", (f"{m}balance_weight=0.1",)),
            ):
                p.rows.append(
                    Row(
                        f"mae_select{suffix}_{key}",
                        table,
                        "mae_select",
                        f"{name} {label}",
                        None,
                        (*dec, *opt),
                        "select",
                    )
                )
        elif table in ("selection", "fast"):
            fast = FAST if table == "fast" else ()
            pre, tag = ("f_", " [frozen MV-MAE]") if fast else ("", "")
            m = "--model.init_args."
            if fast:
                for c in cams:
                    p.rows.append(
                        Row(
                            f"f_mae_diffusion_{c}",
                            table,
                            "mae_diffusion",
                            f"MAE-Diffusion{tag}",
                            (c,),
                            fast,
                            c,
                        )
                    )
            # The selector never trains here; on the frozen path its (unused) estimator must still be one
            # that needs no backward through the MV-MAE.
            unused = (f"{m}objective_args={{space: context}}",) if fast else ()
            heads, copies = f"{m}decoder_per_view=true", f"{m}phi_per_view=true"
            # The one policy for every view (the selector never switched on), alone and with each
            # candidate fix of what sharing it costs: the seen view's context tokens flagged for the
            # decoder (mark_visible); chunk t alone (lambda1 = 0: whether the paper's weight on chunk
            # t+T, which never starts before step T, costs the first moves); a decoder per camera
            # (decoder_per_view: whether sharing the decoder costs the long moves); and a decoder per
            # camera without L_MAE (lambda2 = 0: whether reconstructing every view, which the
            # MAE-Diffusion rows train with too, holds back a phi that serves every camera); and a
            # decoder per camera whose phi learns from one camera's action losses alone (phi_views:
            # whether sharing phi costs the camera it is trained for); and a decoder and a phi per
            # camera (phi_per_view: a copy of the MV-MAE for each camera, the full-rank bound of any
            # per-camera adapter). The frozen path has no L_MAE and no phi to train, so the last
            # three have no frozen twin (``twin`` false).
            for suffix, label, opt, twin in (
                ("", "", (), True),
                ("_mark", ", seen view marked", (f"{m}mark_visible=true",), True),
                ("_t", ", chunk t only", (f"{m}lambda1=0.0",), True),
                ("_heads", ", a decoder per camera", (heads,), True),
                ("_heads_nomae", ", a decoder per camera, no L_MAE", (heads, f"{m}lambda2=0.0"), False),
                *(
                    (
                        f"_heads_phi_{c}",
                        f", a decoder per camera, phi from {c} only",
                        (heads, f"{m}phi_views=[{c}]"),
                        False,
                    )
                    for c in cams
                ),
                (
                    "_per_view",
                    ", a decoder and a phi per camera",
                    (heads, copies),
                    False,
                ),
            ):
                if fast and not twin:
                    continue
                p.rows.append(
                    Row(
                        f"{pre}mae_agnostic{suffix}",
                        table,
                        "mae_select",
                        f"One policy for every view{label}{tag}",
                        None,
                        (*fast, *unused, f"{m}stage_two_at=1.0", *opt),
                        "select",
                        tuple(cams),
                    )
                )
            cf, every = f"{m}objective=counterfactual", f"{m}objective_args={{train_views: all}}"
            for key, label, opt, twin in (
                ("cf", "counterfactual, theta on the chosen view", (cf,), True),
                ("cf_heads", "counterfactual, a decoder per camera", (cf, heads), True),
                (
                    "cf_per_view",
                    "counterfactual, a decoder and a phi per camera",
                    (cf, heads, copies),
                    False,
                ),
                (
                    # Each camera's decoder and phi then learn chunk t+T from every sample, not only
                    # from those whose camera was chosen: whether the per-camera policy's fewer
                    # samples are what it still loses.
                    "cf_all_per_view",
                    "counterfactual, a decoder and a phi per camera, theta on every view",
                    (cf, heads, copies, every),
                    False,
                ),
                (
                    # A diagnosis of the row above, not a candidate method: with lambda1 = 1 each
                    # camera's copy learns the action at weight 1 against its share of L_MAE (1/2
                    # from chunk t, 1/2 from chunk t+T), as MAE-Diffusion on that camera does;
                    # lambda1 = 2 gives it 1.5. Whether that mix costs the per-camera copy the carry.
                    "cf_all_per_view_l1",
                    "counterfactual, a decoder and a phi per camera, theta on every view, lambda1 = 1",
                    (cf, heads, copies, every, f"{m}lambda1=1.0"),
                    False,
                ),
                (
                    # A diagnosis too: without the one gradient-norm clip over both cameras' copies
                    # (Lightning clips the norm of every parameter's gradient together), whether the
                    # `top` copy's gradients shrink the `left` copy's steps.
                    "cf_all_per_view_noclip",
                    "counterfactual, a decoder and a phi per camera, theta on every view, no gradient clip",
                    (cf, heads, copies, every, "--trainer.gradient_clip_val=null"),
                    False,
                ),
                (
                    # Each camera's copy trained on chunk t of every sample, and in stage two on
                    # chunk t+T of every sample (stage one draws one camera for it, as Algorithm 1
                    # does), at the weights the chunk-pair MAE-Diffusion row gives its one camera
                    # (1 : lambda1 : L_MAE = 1 : 2 : 1; a copy's chunk-t share is 1/V and its L_MAE
                    # is over half the batch at weight lambda2, so lambda2 = 1/2). Whether the drawn
                    # view's half of chunk t, and L_MAE's double weight against it, cost the copy
                    # the carry.
                    "cf_all_per_view_indep",
                    "counterfactual, a decoder and a phi per camera, theta on every view, chunk t on "
                    "every view, lambda2 = 1/2",
                    (cf, heads, copies, every, f"{m}chunk_t_views=all", f"{m}lambda2=0.5"),
                    False,
                ),
                (
                    # The row above with stage two from the first step, so that chunk t+T too trains
                    # every camera's copy on every sample throughout: each copy then learns exactly
                    # the chunk-pair MAE-Diffusion row's loss, 1 : 2 : 1, from the first step.
                    "cf_all_per_view_indep_s2",
                    "counterfactual, a decoder and a phi per camera, theta on every view, chunk t on "
                    "every view, lambda2 = 1/2, stage two from the start",
                    (
                        cf,
                        heads,
                        copies,
                        every,
                        f"{m}chunk_t_views=all",
                        f"{m}lambda2=0.5",
                        f"{m}stage_two_at=0.0",
                    ),
                    False,
                ),
                (
                    "cf_all",
                    "counterfactual, theta on every view",
                    (cf, every),
                    True,
                ),
                (
                    "ctx",
                    "straight-through in context space",
                    (f"{m}objective_args={{space: context}}",),
                    True,
                ),
            ):
                if fast and not twin:
                    continue
                p.rows.append(
                    Row(
                        f"{pre}mae_select_{key}",
                        table,
                        "mae_select",
                        f"MAE-Select, {label}{tag}",
                        None,
                        (*fast, *opt),
                        "select",
                    )
                )
            if not fast:
                # A diagnosis, not a method: MAE-Diffusion on one camera trained on the chunk pairs of
                # Eq. 5 (chunk t plus lambda1 times chunk t+T, MAE-Select's sample index), no second
                # camera and no selector. Whether the two-chunk objective itself, rather than sharing
                # the training with another camera's copy, costs the per-camera policy the carry.
                p.rows += [
                    Row(
                        f"mae_diffusion_{c}_pairs",
                        table,
                        "mae_diffusion",
                        "MAE-Diffusion on the chunk pairs of Eq. 5 (no selector)",
                        (c,),
                        ("--data.init_args.pairs=true",),
                        c,
                    )
                    for c in cams
                ]
                # Which part of the pairs costs the one-camera policy its own start (issue 18): the
                # pairs' sample index alone (its 7% fewer chunk starts; lambda1 = 0 leaves chunk t+T
                # out), or the action terms' weight against L_MAE (3 : 1 with lambda1 = 2; lambda2 =
                # 3 gives the single-chunk row's 1 : 1).
                for suffix, label, opt in (
                    ("_t", "chunk t only (lambda1 = 0)", "--model.init_args.lambda1=0.0"),
                    (
                        "_mae3",
                        "L_MAE at the single-chunk share (lambda2 = 3)",
                        "--model.init_args.lambda2=3.0",
                    ),
                ):
                    p.rows += [
                        Row(
                            f"mae_diffusion_{c}_pairs{suffix}",
                            table,
                            "mae_diffusion",
                            f"MAE-Diffusion on the chunk pairs of Eq. 5, {label}",
                            (c,),
                            ("--data.init_args.pairs=true", opt),
                            c,
                        )
                        for c in cams
                    ]
                # Not the paper's method: the selector over one Diffusion Policy per camera (its own
                # ResNet and decoder), with the settings of the best MAE-Select row above. Where
                # MAE-Select loses because its MV-MAE context does, this asks whether a trained
                # selector pays over the policies that a fixed hand-over made win.
                p.rows.append(
                    Row(
                        "dp_select",
                        table,
                        "dp_select",
                        "DP-Select: a Diffusion Policy per camera, counterfactual selector (not the paper's)",
                        None,
                        (),
                        "select",
                    )
                )
        elif table == "seeds":
            # The same configurations trained from another seed (weights, batch order, noise draws;
            # the episode split and the evaluation seeds stay): how far one row's result moves by
            # training chance alone, the floor under any difference between two rows of a table.
            # Seed 1 first for every row: its rows were the first to run, and their labels stay.
            twins = {r.key: r for r in plan(task, ["table1", "selection"], cams).rows}
            for seed in (1, 2):
                for key in (
                    *(f"mae_diffusion_{c}" for c in cams),
                    "mae_select_cf_all_per_view",
                    "mae_select_cf_all_per_view_indep",
                    "mae_select_cf_all_per_view_indep_s2",
                    # Eq. 5's chunk pairs on one camera: the loss each copy above learns, without
                    # a second copy. Whether it carries over seeds as MAE-Diffusion does.
                    *(f"mae_diffusion_{c}_pairs" for c in cams),
                ):
                    twin = twins[key]
                    p.rows.append(
                        replace(
                            twin,
                            key=f"{key}_seed{seed}",
                            table=table,
                            label=f"{twin.label}, training seed {seed}",
                            args=(*twin.args, f"--seed_everything={seed}"),
                        )
                    )
        else:
            raise SystemExit(f"reproduce: unknown table {table!r}; choose from {', '.join(TABLES)}")
    seen: dict[str, Row] = {}
    for r in p.rows:
        seen.setdefault(r.key, r)
    p.rows = list(seen.values())
    return p


def uses_mae(row: Row) -> bool:
    return row.method.startswith("mae")


# --------------------------------------------------------------------------------------------- runs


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


def file_sha256(path: Path) -> str:
    """The first 16 hex digits of a file's SHA-256 (to tell checkpoints apart, not to secure them)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()[:16]


def weights_sha256(ckpt: Path) -> str:
    """The first 16 hex digits of the SHA-256 of a checkpoint's weights alone (``state_dict``: names,
    dtypes, shapes and values, in name order). A checkpoint file also stores the code's
    hyperparameters, so two files of the same weights written by two commits have two file
    digests and one weights digest."""
    h = hashlib.sha256()
    for name, value in sorted(torch_load(ckpt)["state_dict"].items()):
        h.update(f"{name}:{value.dtype}:{tuple(value.shape)}".encode())
        h.update(value.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:12]


SETTINGS = ("policy", "mae", "eval", "episodes", "selector", "resnet")
"""The parts of the size file that the whole-file digest (the first way rows were stored) read."""


def settings_digest(s: dict) -> str:
    """Digest of every part of the size file: how rows were stored before they had their own."""
    return digest({k: s.get(k) for k in SETTINGS})


def decoder_of(method: str, args=()) -> str:
    """The action decoder a row trains: ``act`` (the ACT rows, or a row given
    ``configs/decoders/act.yaml``) or ``diffusion`` (every other config's)."""
    act = method in ("act", "mae_act") or "configs/decoders/act.yaml" in args
    return "act" if act else "diffusion"


def row_settings(method: str, views, s: dict, args=(), epochs: int | None = None) -> str:
    """Digest of the parts of size ``s`` that a row of ``method``, ``views`` and extra ``args`` reads.

    A ResNet row reads its own decoder family's ResNet only, not the MV-MAE's pretraining or the
    selector; an MAE row does not read the ResNet; only MAE-Select (``views`` None, or ``"select"``
    as stored) reads the selector; only diffusion rows read ``diffusion``. Changing the stage-0
    epochs therefore reruns the MAE rows and keeps the ResNet baselines, and a diffusion setting
    keeps the ACT rows. Under a wall-clock ``budget`` the row's own ``epochs`` count too.
    """
    parts = {k: s.get(k) for k in ("policy", "eval", "episodes")}
    if s.get("cameras"):  # only then: the rows of the task's own pair keep their digests
        parts["cameras"] = s["cameras"]
    if s.get("budget"):
        parts["budget"], parts["epochs"] = s["budget"], epochs
    decoder = decoder_of(method, args)
    if method.startswith("mae"):
        parts["mae"] = s.get("mae")
    else:
        parts["resnet"] = (s.get("resnet") or {}).get(decoder)
    if views is None or views == "select":
        parts["selector"] = s.get("selector")
    if decoder == "diffusion" and s.get("diffusion"):
        parts["diffusion"] = s["diffusion"]
    return digest(parts)


def older_digests(r: dict, s: dict) -> set[str]:
    """The digests a row run with size ``s`` was stored under before :func:`row_settings`: the whole
    file's, then (until the ``diffusion`` part) one that read the whole ``resnet`` part."""
    keys = ["policy", "eval", "episodes", "mae" if r["method"].startswith("mae") else "resnet"]
    if r["views"] is None or r["views"] == "select":
        keys.append("selector")
    return {settings_digest(s), digest({k: s.get(k) for k in keys})}


def give_rows_own_settings(results: dict) -> bool:
    """Rows stored under an older digest (:func:`older_digests`) of the size they ran with get the
    current one, so a later change to a part they do not read keeps them; True if any row changed."""
    changed = False
    size = results.get("size")
    if not size:
        return changed
    for r in results.get("rows", {}).values():
        now = row_settings(r["method"], r["views"], size, r.get("extra_args", ()), r.get("epochs"))
        if r.get("settings") != now and r.get("settings") in older_digests(r, size):
            r["settings"], changed = now, True
    return changed


def current_mae(mae: dict | None) -> str | None:
    """The SHA-256 prefix of the task's MV-MAE checkpoint as it is on disk now (None before stage 0
    ran on this machine). Read from the file, not the record: a machine that pretrained again may
    have written other weights to the same path."""
    ckpt = Path(mae["ckpt"]) if mae and mae.get("ckpt") else None
    return file_sha256(ckpt) if ckpt is not None and ckpt.exists() else None


def on_other_mae(r: dict, mae_sha: str | None) -> bool:
    """Whether stored row ``r`` was trained on another MV-MAE than ``mae_sha`` (the task's now).
    Pretraining is not bitwise repeatable across machines, so one table's MAE rows must share it."""
    return bool(mae_sha and r.get("mae_ckpt_sha256") and r["mae_ckpt_sha256"] != mae_sha)


def on_other_data(r: dict, data_sha: str | None) -> bool:
    """Whether stored row ``r`` was trained on other demonstrations than ``data_sha`` (the task's
    now). Machines do not all collect the same demonstrations from the same seeds, and a row kept
    from another machine's collection must not be compared with this one's rows. Rows stored before
    rows recorded their demonstrations are not known to differ."""
    return bool(data_sha and r.get("data_sha256") and r["data_sha256"] != data_sha)


def stale_note(r: dict, d: dict) -> str:
    """What a runs table says after stored row ``r`` of results ``d`` that does not belong in its
    tables: run with other settings, on other demonstrations, or on another MV-MAE than the
    task's ("" if none)."""
    if not row_is_current(r, d["size"]):
        return " (other settings: not in the tables above)"
    data = (d.get("collect") or {}).get("data_sha256")
    if on_other_data(r, data):
        return f" (on demonstrations {r['data_sha256'][:8]}, not the task's {data[:8]})"
    mae = (d.get("mae") or {}).get("ckpt_sha256")
    if on_other_mae(r, mae):
        return f" (on MV-MAE {r['mae_ckpt_sha256'][:8]}, not the task's {mae[:8]})"
    return ""


def row_is_current(r: dict, s: dict) -> bool:
    """Whether stored row ``r`` was run with the parts of size ``s`` it depends on."""
    return r.get("settings") == row_settings(
        r["method"], r["views"], s, r.get("extra_args", ()), r.get("epochs")
    )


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


def parts_of(digests: dict[str, str]) -> dict[str, str]:
    """The ``physics`` and ``images`` digests of ``data_digests``'s answer, without ``all``."""
    return {k: v for k, v in digests.items() if k != "all"}


def data_digest(data: Path, episodes: int) -> str:
    """SHA-256 prefix of the first ``episodes`` demonstrations' arrays (actions, states, images), in
    order: whether two machines collected the same demonstrations (MuJoCo is deterministic on one
    machine, not always across them)."""
    return data_digests(data, episodes)["all"]


def data_digests(data: Path, episodes: int) -> dict[str, str]:
    """The digest of every array (``all``, as ``data_digest``), and of its two parts: ``physics``
    (actions and states) and ``images`` (``observations/images/*``). Where two machines'
    demonstrations differ, these say whether the simulation or only the rendering did.

    Reading every array costs seconds at CPU size and more at paper size, on every call, so the
    digests are kept in ``data/../logs/data_digest.json`` beside the files' names, sizes and
    modification times, and read again only when one of those changed."""
    from maeselect.sim.episode_io import episode_path

    files = [episode_path(data, i) for i in range(episodes)]
    stamp = [[f.name, f.stat().st_size, f.stat().st_mtime_ns] for f in files]
    cache = data.parent / "logs" / "data_digest.json"
    kept = json.loads(cache.read_text()) if cache.exists() else {}
    if kept.get("files") == stamp and "parts" in kept:
        return {"all": kept["data_sha256"], **kept["parts"]}
    now = _read_digests(files)
    cache.parent.mkdir(parents=True, exist_ok=True)
    atomic_json(cache, {"files": stamp, "data_sha256": now["all"], "parts": parts_of(now)})
    return now


IMAGES = "observations/images"


def final_states(data: Path, episodes: int) -> list[list[float]]:
    """The last recorded joint state of each of the first ``episodes`` demonstrations, ``[E][Q]``.

    Two machines' digests say only whether their demonstrations differ; these say by how much
    (``state_gap``), so that a bit-level difference in the simulation is told from another
    trajectory."""
    from maeselect.sim.episode_io import episode_path, read_episode

    return [
        [float(x) for x in read_episode(episode_path(data, i), cameras=[]).qpos[-1]] for i in range(episodes)
    ]


def state_gap(a: list[list[float]] | None, b: list[list[float]] | None) -> float | None:
    """The largest absolute difference between two ``final_states`` answers (None where either is
    missing or they do not have the same shape)."""
    if not a or not b or len(a) != len(b) or any(len(x) != len(y) for x, y in zip(a, b, strict=True)):
        return None
    return max(abs(u - v) for x, y in zip(a, b, strict=True) for u, v in zip(x, y, strict=True))


def _read_digests(files: list[Path]) -> dict[str, str]:
    import h5py

    hs = {k: hashlib.sha256() for k in ("all", "physics", "images")}
    for path in files:
        with h5py.File(path, "r") as f:
            for key in sorted(_datasets(f)):
                part = hs["images" if key.startswith(IMAGES) else "physics"]
                for h in (hs["all"], part):
                    h.update(key.encode())
                    h.update(f[key][()].tobytes())
    return {k: h.hexdigest()[:16] for k, h in hs.items()}


def _datasets(f) -> list[str]:
    """The path of every dataset in an open HDF5 file."""
    names: list[str] = []
    f.visititems(lambda name, obj: names.append(name) if hasattr(obj, "dtype") else None)
    return names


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


def install_mae(
    given: Path,
    ckpt: Path,
    record: Path,
    want: str,
    data_sha: str,
    data_parts: dict | None = None,
    data: Path | None = None,
    episodes: int = 0,
) -> dict:
    """Make ``given`` (a ``--export-mae`` checkpoint, with its ``.json`` beside it) this task's
    MV-MAE, after checking it was pretrained with this size's settings on these demonstrations.
    ``data_parts``: these demonstrations' ``physics`` and ``images`` digests, to name which differ;
    ``data``, ``episodes``: where they are, to say by how much (``final_states``, read only then)."""
    meta_file = given.with_suffix(".json")
    if not given.is_file() or not meta_file.is_file():
        raise SystemExit(
            f"reproduce: --mae-ckpt {given}: needs the file and {meta_file.name} beside it (--export-mae)"
        )
    meta = json.loads(meta_file.read_text())
    if meta.get("settings") != want:
        raise SystemExit(
            f"reproduce: --mae-ckpt {given} was pretrained with MV-MAE settings {meta.get('settings')}, "
            f"this size file's are {want}: pretrain here instead (leave out --mae-ckpt)"
        )
    if meta.get("data_sha256") != data_sha:
        then, now = meta.get("data_parts_sha256") or {}, data_parts or {}
        which = [k for k in ("physics", "images") if k in then and k in now and then[k] != now[k]]
        part = f"; they differ in: {', '.join(which)}" if which else ""
        now_states = final_states(data, episodes) if data is not None and meta.get("final_qpos") else None
        if (gap := state_gap(meta.get("final_qpos"), now_states)) is not None:
            part += "; the episodes' last joint states " + (
                f"differ by at most {gap:.3g}" if gap else "are the same"
            )
        raise SystemExit(
            f"reproduce: --mae-ckpt {given} was pretrained on demonstrations {meta.get('data_sha256')}, "
            f"these are {data_sha} (collected on another machine?{part}): pretrain here instead"
        )
    if file_sha256(given) != meta.get("ckpt_sha256"):
        raise SystemExit(f"reproduce: --mae-ckpt {given}: its sha256 is not the one {meta_file.name} records")
    atomic_copy(given, ckpt)
    out = {
        **{k: v for k, v in meta.items() if k != "final_qpos"},
        "ckpt": str(ckpt),
        "imported_from": str(given),
    }
    atomic_json(record, out)
    return out


def export_mae(work: Path, out: Path, episodes: int) -> None:
    """Write this task's MV-MAE to ``out`` and its record (settings, demonstrations, sha256) to
    ``out`` with ``.json``, so that another machine's rows can load the same weights (--mae-ckpt).
    The record keeps the demonstrations' ``physics`` and ``images`` digests too (``episodes`` of
    them), so that a machine whose demonstrations differ is told which part does."""
    record = work / "logs" / "mae.json"
    if not record.exists():
        raise SystemExit(f"reproduce: --export-mae: no MV-MAE in {work} yet (run an MAE row first)")
    meta = json.loads(record.read_text())
    ckpt = Path(meta["ckpt"])
    sha = file_sha256(ckpt)
    if not meta.get("data_sha256"):
        raise SystemExit(
            f"reproduce: --export-mae: {record} names no demonstrations (pretrained by older code)"
        )
    atomic_copy(ckpt, out)
    keep = ("settings", "data_sha256", "train_wall_s")
    parts = data_digests(work / "data", episodes)
    if parts["all"] != meta["data_sha256"]:
        raise SystemExit(f"reproduce: --export-mae: {work / 'data'} is no longer the data {record} names")
    atomic_json(
        out.with_suffix(".json"),
        {
            **{k: meta[k] for k in keep if k in meta},
            "data_parts_sha256": parts_of(parts),
            "ckpt_sha256": sha,
            "weights_sha256": weights_sha256(ckpt),
            "final_qpos": final_states(work / "data", episodes),
        },
    )
    print(f"wrote {out} (sha256 {sha[:8]}) and {out.with_suffix('.json').name}")


def publish(src: Path, name: str) -> str:
    """Copy a picture a run wrote under ``repro/`` (ignored by git) to ``bench/results/name``, whole
    or not at all; returns the path relative to the repository."""
    dst = RESULTS / name
    atomic_copy(src, dst)
    return str(dst.relative_to(ROOT)) if dst.is_relative_to(ROOT) else str(dst)


def atomic_copy(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` through a temporary file and a rename: whole or not at all."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f"{dst.name}.{os.getpid()}.tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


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
    """The ``cli.py fit`` command of ``row``; the size overlay ``work/policy_size.yaml`` must exist.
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
        [*configs, work / "policy_size.yaml"],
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


def torch_load(ckpt: Path) -> dict:
    import torch

    return torch.load(ckpt, map_location="cpu", weights_only=False)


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
) -> dict:
    """Train, evaluate and describe one row. An interrupted fit of the same ``settings`` (its run
    folder's attempt record says which) goes on from its ``last.ckpt`` when ``resume``; the row
    then records each resumed part under ``resumed``."""
    home = home_of(work, s)
    run_dir = home / "runs" / row.key
    mae_sha = mae.get("ckpt_sha256") if mae and uses_mae(row) else None
    last, attempt = begin_attempt(run_dir, settings, mae_sha, resume)
    started_at = attempt["commit"]  # the code that started this row (HEAD may move while it runs)
    cmd = fit_args(task, row, work, s, mae["ckpt"] if mae else None, epochs)
    go_on = ["--ckpt_path", str(last)] if last else []
    train_s = run_logged(cmd + go_on, home / "logs" / f"{row.key}.fit.txt", work, threads)
    train_s += sum(p["train_s"] for p in attempt["parts"])
    found = sorted(run_dir.rglob("last.ckpt"))
    if len(found) != 1:
        raise RuntimeError(f"{row.key}: expected one last.ckpt under {run_dir}, found {found}")
    ckpt = found[0]
    if attempt["parts"]:
        merge_metrics(ckpt.parent.parent, attempt["parts"])
    steps, epochs = steps_of(ckpt), epochs or s["policy"]["trainer"]["max_epochs"]
    ev = s["eval"]
    eval_s, reports = 0.0, {}
    for view in row.evals or (None,):
        name = row.key if view is None else f"{row.key}@{view}"
        eval_s += run_logged(
            [
                sys.executable,
                str(ROOT / "cli.py"),
                "eval",
                "--ckpt_path",
                str(ckpt),
                "--episodes",
                str(ev["episodes"]),
                "--seed",
                str(ev["seed"]),
                "--out",
                str(home / "eval" / name),
                "--no-progress",
                "--fresh",
                "--device",
                str(ev.get("device", "cpu")),
                *(["--views", view] if view else []),
            ],
            home / "logs" / f"{name}.eval.txt",
            work,
            threads,
        )
        reports[view] = json.loads((home / "eval" / name / "eval.json").read_text())
    # Only now is the attempt over: a row cut during its evaluation goes on from its last epoch
    # (a fit with nothing left to train), not from epoch 0.
    (run_dir / ATTEMPT).unlink()
    out = home / "eval" / row.key
    report = next(iter(reports.values()))
    vc = report["view_counts"]
    pictures = {}
    if row.views is None and (out / "views.png").exists():  # the chosen views, kept with the results
        pictures["views_png"] = publish(out / "views.png", f"repro_{task}_{row.key}_views.png")
    return {
        **pictures,
        "table": row.table,
        "label": row.label,
        "column": row.column,
        "method": row.method,
        "views": list(row.views) if row.views else "select",
        "extra_args": list(row.args),
        "successes": report["successes"],
        "n_episodes": report["n_episodes"],
        "success_rate": report["success_rate"],
        "ci95": report["ci95"],
        "stage_fractions": report["stage_fractions"],
        "view_counts": {"overall": vc["overall"], "per_stage": vc.get("per_stage")},
        "train_wall_s": round(train_s, 1),
        "eval_wall_s": round(eval_s, 1),
        "steps": steps,
        "epochs": epochs,
        **({"budget_s": s["budget"]["wall_clock_s"]} if s.get("budget") else {}),
        **val_l1_fields(run_dir),
        "threads": threads,
        "eval_seeds": [ev["seed"], ev["seed"] + ev["episodes"] - 1],
        **({"view_evals": {v: summary(r) for v, r in reports.items()}} if row.evals else {}),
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


def summary(report: dict) -> dict:
    """The figures of one evaluation that a table cell needs."""
    keys = ("successes", "n_episodes", "success_rate", "ci95", "stage_fractions")
    return {k: report[k] for k in keys}


# ------------------------------------------------------------------------------------------ results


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
) -> Path:
    s = size(task)
    p = plan(task, tables, size_cameras(task, s))
    rows = [r for r in p.rows if not only or r.key in only]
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
    todo = [
        r
        for r in rows
        if results["rows"].get(r.key, {}).get("settings") != wanted(r) or r.key in stale_mae + stale_data
    ]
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
            overlay_file(work, "policy_size", s["policy"])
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

    def one(r: Row) -> None:
        t0 = time.perf_counter()
        say(f"  start {r.key}")
        res = run_row(
            task, r, work, s, results.get("mae"), threads, epochs.get(r.key), wanted(r), resume=not fresh
        )
        res["settings"] = wanted(r)
        res["data_sha256"] = results["collect"]["data_sha256"]  # the demonstrations it was trained on
        with lock:
            results["rows"][r.key] = res
            mine.add(r.key)
            save_results(path, results, mine)
            finished.append(r.key)
            done = len(finished)
        # wall time per finished row (rows side by side included) times the rows left
        left = (time.perf_counter() - t_start) / done * (len(todo) - done)
        evals = res.get("view_evals") or {"": res}  # a view-agnostic row: each camera's score
        score = ", ".join(f"{v} {e['successes']}/{e['n_episodes']}".strip() for v, e in evals.items())
        say(
            f"  done  {r.key}: {score} in {time.perf_counter() - t0:.0f} s "
            f"({done}/{len(todo)}; about {left / 60:.0f} min left)"
        )

    with ThreadPoolExecutor(jobs) as pool:
        for f in [pool.submit(one, r) for r in todo]:
            f.result()
    return path


# --------------------------------------------------------------------------------------- BENCHMARKS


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


def budget_md(budgets: list[dict]) -> list[str]:
    """The equal-wall-clock tables, one per budget results file (see the module docstring)."""
    out = []
    for d in budgets:
        w = d["size"]["budget"]["wall_clock_s"]
        other = d["size"]["budget"].get("time_from")
        table = (
            f"`{other}`'s equal-epoch table, where an epoch is the same work as on this task"
            if other and other != d["task"]
            else "the equal-epoch table"
        )
        out += [
            f"## {d['task']}: equal training wall-clock, {w / 60:.1f} min a row",
            "",
            f"Every row trained for the whole epochs nearest to {w:.0f} s at its own time per epoch in "
            f"{table} (the same settings otherwise; two rows side by side on 2 cores), "
            f"then was evaluated on the same seeds. Size file `bench/{d['size_file']}`; rows marked "
            "reused are the equal-epoch run itself (the budget gave it the same epochs). The train "
            "minutes below are each run's own wall time under whatever else ran beside it; the "
            "budget itself is the epochs.",
            "",
        ]
        for table in ("table1", "selection", "seeds"):
            lines = table_md(table, [d], cell=epochs_cell)
            if lines:
                out += [*lines, "", *table_md(table, [d], cell=stages_cell), ""]
        out += ["| row | epochs | steps | train min | reused | command |", "|---|---|---|---|---|---|"]
        for key, r in current(d).items():
            out.append(
                f"| `{key}` | {r['epochs']} | {r['steps']} | {r['train_wall_s'] / 60:.1f} | "
                f"{'yes' if r.get('reused') else ''} | `{r['command']}` |"
            )
        out.append("")
    return out


def sized_md(sized: list[tuple[str, dict]]) -> list[str]:
    """The tables of each results subfolder without a budget: the same rows at another size (more
    epochs, another MV-MAE), one section per (folder, task) with its runs and MV-MAE."""
    out = []
    for folder, d in sized:
        epochs = d["size"]["policy"]["trainer"]["max_epochs"]
        mae = (d.get("mae") or {}).get("ckpt_sha256")
        pair = f", cameras {' and '.join(d['size']['cameras'])}" if d["size"].get("cameras") else ""
        out += [
            f"## {d['task']}: {epochs} epochs a row{pair} (`bench/results/{folder}/`)",
            "",
            f"Size file `bench/{d['size_file']}`; demonstrations from the same seeds, and the same "
            f"evaluation seeds, as every table of this task. Each row's command is in its record in "
            f"`bench/results/{folder}/"
            f"repro_{d['task']}.json`."
            + (f" The task's MV-MAE: checkpoint sha256 {mae[:8]}." if mae else ""),
            "",
        ]
        for table in ("table1", "selection", "seeds"):
            lines = table_md(table, [d])
            if lines:
                out += [*lines, "", *table_md(table, [d], cell=stages_cell), ""]
        out += ["| row | success | train min | MV-MAE | commit |", "|---|---|---|---|---|"]
        for key, r in d["rows"].items():
            sha, minutes = r.get("mae_ckpt_sha256", "")[:8] or "-", r["train_wall_s"] / 60
            out.append(f"| `{key}` | {pct(r)}{stale_note(r, d)} | {minutes:.1f} | {sha} | {r['commit']} |")
        out.append("")
    return out


def benchmarks_md(
    results: list[dict],
    charts: dict[str, Path | None],
    budgets: list[dict] | None = None,
    sized: list[tuple[str, dict]] | None = None,
) -> str:
    """The Markdown of every results file (``charts``: task -> its stages chart, drawn beforehand;
    ``budgets``: equal-wall-clock results files, each its own table)."""
    out = [
        "# BENCHMARKS: the paper's comparison at CPU scale",
        "",
        "Generated by `bench/reproduce.py` from `bench/results/repro_*.json` (do not edit by hand:",
        "`.venv/bin/python bench/reproduce.py --report` rebuilds it). Success rates over the same 50",
        "fixed evaluation seeds for every row, with 95% Wilson intervals and the successes; every row of",
        "a task is trained on the same demonstrations for the same number of epochs.",
        "",
    ]
    intro = ROOT / "bench" / "BENCHMARKS_intro.md"
    if intro.exists():
        out += [intro.read_text().rstrip(), ""]
    titles = {
        "table1": "Table 1: Diffusion Policy, MAE-Diffusion and MAE-Select",
        "table2": "Table 2: the ACT decoder",
        "table3": "Table 3: MAE-Encoder against MAE-Diffusion",
        "anticollapse": "MAE-Select's anti-collapse options (item 3 of issue 7)",
        "anticollapse_act": "MAE-Select (ACT) with each anti-collapse option (item 3 of issue 7)",
        "selection": "Selector objectives and the view-agnostic policy (issue 18)",
        "seeds": "The same rows from another training seed (issue 18)",
        "fast": "The frozen-MV-MAE fast path against the paper's path (issue 19)",
    }
    for table, title in titles.items():
        lines = table_md(table, results)
        if lines:
            # Where most cells are near zero, how far each row gets through the task is what differs.
            order = "; ".join(
                f"{d['task']}: " + " / ".join(next(iter(d["rows"].values()))["stage_fractions"])
                for d in results
                if any(in_table(r, table) for r in d["rows"].values())
            )
            out += [f"## {title}", "", *lines, ""]
            out += [f"Stages reached, % of the episodes ({order}; the last is success):", ""]
            out += [*table_md(table, results, cell=stages_cell), ""]
    out += budget_md(budgets or [])
    out += sized_md(sized or [])
    peers = ROOT / "bench" / "BENCHMARKS_peers.md"  # LeRobot's own ACT and DP (bench/peers/lerobot)
    if peers.exists():
        out += [peers.read_text().rstrip(), ""]
    for d in results:
        out += [
            f"## {d['task']}: runs",
            "",
            f"Demonstrations: {d['size']['episodes']}, collected at {d['size']['collect_image_size']} px "
            f"({d.get('collect', {}).get('collect_wall_s', '?')} s). Host: {d['host']}.",
            "",
        ]
        png = charts.get(d["task"])
        if png is not None:
            out += [f"![stages reached per row]({picture(png.name)})", ""]
        if d.get("mae"):
            out += [
                "MV-MAE pretraining (stage 0, shared by every MAE row): "
                f"{d['mae']['train_wall_s'] / 60:.1f} min"
                + (f", checkpoint sha256 {sha[:8]}." if (sha := d["mae"].get("ckpt_sha256")) else "."),
                "",
            ]
            if (grid := picture(f"repro_{d['task']}_mae_reconstruction.png")) is not None:
                out += [f"![its reconstructions, last epoch]({grid})", ""]
        out += [
            "| row | success | reached stages | val L1 | train min | steps (epochs) | eval s | threads "
            "| commit |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for key, r in d["rows"].items():
            stages = ", ".join(f"{k} {v:.0%}" for k, v in r["stage_fractions"].items()) + stale_note(r, d)
            l1 = r.get("val_action_l1")
            out.append(
                f"| `{key}` | {pct(r)} | {stages} | {'-' if l1 is None else f'{l1:.4f}'} | "
                f"{r['train_wall_s'] / 60:.1f} | "
                f"{r['steps']} ({r['epochs']}) | {r['eval_wall_s']:.0f} | {r['threads']} | {r['commit']} |"
            )
        sel = [(k, r) for k, r in d["rows"].items() if r["views"] == "select"]
        for key, r in sel:
            ps = r["view_counts"].get("per_stage") or {}
            if ps:
                cams = list(r["view_counts"]["overall"])
                out += [
                    "",
                    f"`{key}`: views chosen per task phase (chunks that started in it, over all episodes):",
                    "",
                    "| phase | " + " | ".join(cams) + " |",
                    "|---" * (len(cams) + 1) + "|",
                ]
                for phase, counts in ps.items():
                    if sum(counts.values()):
                        out.append(f"| {phase} | " + " | ".join(str(counts[c]) for c in cams) + " |")
                if (views := picture(f"repro_{d['task']}_{key}_views.png")) is not None:
                    out += ["", f"![`{key}`: the view chosen at each chunk of each episode]({views})"]
        out += [
            "",
            "Commands, run from the repository root (each row's CSV log and checkpoint land in "
            f"`repro/{d['task']}/runs/<row>/version_0/`; the evaluation is `python cli.py eval --ckpt_path "
            f"repro/{d['task']}/runs/<row>/version_0/checkpoints/last.ckpt --episodes "
            f"{d['size']['eval']['episodes']} --seed {d['size']['eval']['seed']} "
            f"--out repro/{d['task']}/eval/<row>`):",
            "",
        ]
        for key, r in d["rows"].items():
            out.append(f"- `{key}`: `{r['command']}`")
        out.append("")
    return "\n".join(out) + "\n"


def picture(name: str) -> Path | None:
    """``bench/results/name`` relative to the repository (as BENCHMARKS.md links it), if it exists."""
    path = RESULTS / name
    if not path.exists():
        return None
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def stages_png(d: dict) -> Path | None:
    """One picture per task, ``repro_<task>_stages.png``, from its results JSON: for every current row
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
    return save_figure(fig, RESULTS / f"repro_{d['task']}_stages.png")


def views_png(d: dict) -> Path | None:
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
    return save_figure(fig, RESULTS / f"repro_{d['task']}_views_per_phase.png")


def write_benchmarks(path: Path) -> Path:
    """BENCHMARKS.md from the results in RESULTS, with the tables of each of its subfolders."""
    folder = RESULTS
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")  # two calls ending together: two names
    results = [json.loads(p.read_text()) for p in sorted(folder.glob("repro_*.json"))]
    results = [d for d in results if d.get("rows")]
    subs = [(p.parent.name, json.loads(p.read_text())) for p in sorted(folder.glob("*/repro_*.json"))]
    subs = [(name, d) for name, d in subs if d.get("rows")]
    for _, d in subs:
        give_rows_own_settings(d)
    budgets = [d for _, d in subs if d.get("size", {}).get("budget")]
    sized = [(name, d) for name, d in subs if not d.get("size", {}).get("budget")]
    for d in results:
        give_rows_own_settings(d)
    charts = {d["task"]: stages_png(d) for d in results}
    for d in results:
        views_png(d)
    tmp.write_text(benchmarks_md(results, charts, budgets, sized))
    os.replace(tmp, path)
    return path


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
            )
            print(f"results: {path}")
    finally:  # an error must not leave the next in-process call with this call's folder and size
        RESULTS, SIZE_FILE = report_from, size_from
    print(f"wrote {write_benchmarks(Path(a.benchmarks))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
