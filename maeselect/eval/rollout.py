"""Closed-loop evaluation with active view selection: the rollout loop and :func:`evaluate`.

One episode (paper Sec. 3.3, Inference)::

    views = policy.reset(seed)                          # MAE-Select: a uniformly random camera
    obs = task.reset(seed, cameras=views, size=policy.image_size)
    while t < task.episode_len:
        out = policy.act(Observation(frames of `views` only, qpos, t))
        for a in out.actions: task.step(a)              # renders nothing
        views = out.next_views                          # the camera chosen for the next chunk
        render `views` only

so a one-camera policy costs one frame a chunk (``renders == chunks``), never all cameras a step.
With video recording every candidate camera is rendered at every step for the video only; those
frames are counted apart (``video_renders``) and never reach the policy.

An episode succeeds when ``task.success()`` holds at any step (ACT's max reward, LeRobot's
pc_success); all ``episode_len`` steps run, as in ACT. An episode whose simulation goes unstable
(NaN state, a MuJoCo warning, an exception from the physics) or whose policy answers a NaN/inf
action ends there as a *failure* with its ``reason`` (even if it had succeeded before: its states
are not trustworthy), and the evaluation goes on; the next ``reset`` clears the warning counters.

Results depend on the seed only (the policy is re-seeded by ``reset(seed)``), so finished episodes
are appended to ``episodes.jsonl`` as they end and a rerun with the same settings resumes from them.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from maeselect.contract import Observation, Policy
from maeselect.eval import report as report_lib
from maeselect.eval.ensemble import TemporalEnsemble
from maeselect.sim import registry
from maeselect.sim.base import Task

DEFAULT_SEED = 100000
"""First evaluation seed: far above the seeds demonstrations are collected from (0, 1, ...)."""
EPISODES_FILE = "episodes.jsonl"
REPORT_FILE = "eval.json"
PLOT_FILE = "views.png"
VIDEO_DIR = "videos"
VIDEO_SIZE = 240
"""Side of each camera in the videos, in pixels: a size a person can watch, whatever the policy sees."""


class EvalError(ValueError):
    """An evaluation that cannot run: incompatible policy and task, bad views or seeds, stale folder."""


# -- checks ---------------------------------------------------------------------------------------------
def _policy_value(policy, name: str):
    """An attribute of the policy, or else its module's hyper-parameter (CheckpointPolicy), or None."""
    value = getattr(policy, name, None)
    if value is None:
        hparams = getattr(getattr(policy, "module", None), "hparams", None)
        if hparams is not None and hasattr(hparams, "get"):
            value = hparams.get(name)
    return value


def parse_views(spec: str | Sequence[str] | None) -> str | list[str] | None:
    """``None``/``""`` -> None (the policy's own views); ``"select"``; ``"top"`` / ``"top,left"`` -> list."""
    if spec is None:
        return None
    if isinstance(spec, str):
        spec = spec.strip()
        if not spec:
            return None
        if spec == "select":
            return "select"
        names = [s.strip() for s in spec.split(",")]
    else:
        names = [str(s).strip() for s in spec]
    if not names or any(not n for n in names):
        raise EvalError(
            f"--views {spec!r}: give 'select', a camera or comma-separated cameras (no empty names)"
        )
    if len(set(names)) != len(names):
        raise EvalError(f"--views {spec!r} names a camera twice")
    return names


def check_compatible(policy, task: Task, views: str | Sequence[str] | None = None) -> list[str] | None:
    """Refuse a policy that cannot act in ``task`` (another task, unknown cameras, other dims).

    Args:
        policy: anything exposing the :class:`~maeselect.contract.Policy` attributes (``cameras``,
            ``image_size``, ``chunk_size``) and optionally ``task``, ``views``, ``selecting``,
            ``action_dim``, ``state_dim``, ``image_free``.
        task: the task to evaluate in.
        views: the ``--views`` override (see :func:`parse_views`).
    Returns:
        The camera set forced on every chunk, or None when the policy chooses (its own views, or
        MAE-Select's selection).
    Raises:
        EvalError naming the mismatch and the valid choices.
    """
    name = type(policy).__name__
    policy_task = getattr(policy, "task", None)
    if policy_task is not None and policy_task != task.task_id:
        raise EvalError(
            f"the policy ({name}) was trained on task {policy_task!r}; "
            f"it cannot be evaluated on {task.task_id!r}"
        )
    cameras = list(getattr(policy, "cameras", None) or [])
    if not cameras:
        raise EvalError(f"the policy ({name}) names no cameras")
    unknown = [c for c in cameras if c not in task.cameras]
    if unknown:
        raise EvalError(
            f"the policy's cameras {unknown} are not cameras of task {task.task_id!r}; "
            f"the task has {sorted(task.cameras)}"
        )
    own_views = getattr(policy, "views", None)
    if own_views is not None:
        bad = [v for v in own_views if v not in cameras]
        if bad:
            raise EvalError(f"the policy's views {bad} are not among its cameras {cameras}")
    for dim in ("action_dim", "state_dim"):
        value = _policy_value(policy, dim)
        if value is not None and int(value) != int(getattr(task, dim)):
            raise EvalError(
                f"the policy has {dim} = {value} but task {task.task_id!r} has {dim} = {getattr(task, dim)}"
            )
    for attr in ("image_size", "chunk_size"):
        value = getattr(policy, attr, None)
        if not isinstance(value, int | np.integer) or value < 1:
            raise EvalError(f"the policy's {attr} must be a positive int; got {value!r}")

    spec = parse_views(views)
    selecting = bool(getattr(policy, "selecting", False))
    if spec is None:
        return None
    if spec == "select":
        if not selecting:
            raise EvalError(
                f"--views select needs a view-selecting policy (MAE-Select); this {name} has fixed views "
                f"{own_views}; valid --views: {view_choices(policy)}"
            )
        return None
    bad = [v for v in spec if v not in cameras]
    if bad:
        raise EvalError(
            f"--views: camera(s) {bad} unknown to the policy; valid --views: {view_choices(policy)}"
        )
    if selecting and len(spec) != 1:
        raise EvalError(
            f"--views {','.join(spec)}: MAE-Select acts on one camera a chunk; "
            f"force one of {cameras} or 'select'"
        )
    if not selecting and not getattr(policy, "image_free", False) and set(spec) != set(own_views or cameras):
        raise EvalError(
            f"--views {','.join(spec)}: this fixed-view policy was trained on {own_views} and can only be "
            f"given those; valid --views: {view_choices(policy)}"
        )
    return list(spec)


def view_choices(policy) -> list[str]:
    """The ``--views`` values a policy accepts (for error messages)."""
    cameras = list(getattr(policy, "cameras", []))
    if getattr(policy, "selecting", False):
        return ["select", *cameras]
    if getattr(policy, "image_free", False):
        return [*cameras, ",".join(cameras)]
    return [",".join(getattr(policy, "views", None) or cameras)]


def check_seeds(policy, seeds: Iterable[int]) -> list[int]:
    """The evaluation seeds as a list; refuse duplicates and seeds of the training demonstrations.

    The training seeds come from ``policy.train_seeds`` (None when unknown: a warning says the
    check could not be done).
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise EvalError("no evaluation seeds (--episodes must be >= 1)")
    if len(set(seeds)) != len(seeds):
        raise EvalError("evaluation seeds repeat; every episode must meet a different initial state")
    train = getattr(policy, "train_seeds", None)
    if train is None:
        warnings.warn(
            f"the training demonstrations' seeds are unknown for this {type(policy).__name__}; could not "
            "check that the evaluation seeds are disjoint from them",
            stacklevel=2,
        )
        return seeds
    overlap = sorted(set(seeds) & {int(s) for s in train})
    if overlap:
        raise EvalError(
            f"{len(overlap)} evaluation seed(s) were used for training demonstrations (e.g. {overlap[:5]}); "
            f"evaluate on unseen initial states: --seed {max(int(s) for s in train) + 1} or higher"
        )
    return seeds


def _next_views(task: Task, views, policy) -> list[str]:
    views = list(views or [])
    bad = [v for v in views if v not in task.cameras]
    if not views or bad:
        raise EvalError(
            f"{type(policy).__name__} asked for camera(s) {views} (unknown: {bad}); task {task.task_id!r} "
            f"has {sorted(task.cameras)}"
        )
    return views


def _instability(task: Task) -> str | None:
    reason = task.unstable()
    if reason is None and task.data.warning[mujoco.mjtWarning.mjWARN_BADCTRL].number > 0:
        # MuJoCo zeroes a NaN/huge control and goes on; the policy's action was not executed.
        reason = "MuJoCo warning mjWARN_BADCTRL (NaN, inf or huge action)"
    return reason


# -- one episode ------------------------------------------------------------------------------------
@dataclass
class EpisodeRecord:
    """One evaluated episode (a line of episodes.jsonl and an entry of eval.json's ``episodes``)."""

    seed: int
    success: bool = False
    max_reward: float = 0.0
    steps: int = 0
    views: list[list[str]] = field(default_factory=list)
    """The camera(s) given to the policy at each query (chunk), in order."""
    chunk_starts: list[int] = field(default_factory=list)
    """The control step of each query."""
    chunk_stages: list[int] = field(default_factory=list)
    """The task stage reached before each query (max reward so far): which views serve which phase."""
    renders: int = 0
    """Frames rendered for the policy (everything the renderer counted except video frames)."""
    video_renders: int = 0
    reason: str | None = None
    """Why the episode ended abnormally (instability, physics error), else None."""
    wall_time_s: float = 0.0
    timing: dict = field(default_factory=dict)
    video: str | None = None


def run_episode(
    policy: Policy,
    task: Task,
    seed: int,
    views: list[str] | None = None,
    video_cameras: Sequence[str] | None = None,
    video_size: int | None = None,
    temporal_ensemble: float | None = None,
    on_query: Callable[[int], None] | None = None,
) -> tuple[EpisodeRecord, list[np.ndarray] | None]:
    """Roll ``policy`` out in ``task`` from ``seed``.

    Args:
        views: cameras forced on every query (None: the policy's own choice).
        video_cameras: record a video of these cameras (all rendered every step, apart from the
            policy's frames); None records nothing.
        video_size: side of each camera in the video (default :data:`VIDEO_SIZE`); the policy's
            frames keep ``policy.image_size``.
        temporal_ensemble: ACT's coefficient k: query every step and ensemble the overlapping
            chunks (see :mod:`maeselect.eval.ensemble`); None executes chunks whole.
        on_query: called with the step index before each policy query (progress display).
    Returns:
        The record and, when recording, the composed video frames ((H, W_all, 3) uint8 each).
    """
    from maeselect.eval.video import compose

    rec = EpisodeRecord(seed=int(seed))
    t_phys = t_render = t_policy = t_video = 0.0
    size = int(policy.image_size)
    length = int(task.episode_len)
    ensemble = TemporalEnsemble(temporal_ensemble) if temporal_ensemble is not None else None
    frames: list[np.ndarray] | None = [] if video_cameras else None
    video_size = int(video_size or VIDEO_SIZE)
    start_renders = task.renderer.renders
    video_renders = 0

    def record_frame(selected: list[str]) -> None:
        nonlocal t_video, video_renders
        t0, r0 = time.perf_counter(), task.renderer.renders
        shots = {c: task.render(c, video_size) for c in video_cameras}
        frames.append(compose(shots, list(video_cameras), selected))
        video_renders += task.renderer.renders - r0
        t_video += time.perf_counter() - t0

    t_start = time.perf_counter()
    own = policy.reset(seed)  # always: it re-seeds the policy even when its first choice is overridden
    t_policy += time.perf_counter() - t_start  # (the expert plans its episode here)
    wanted = _next_views(task, views or own, policy)
    t0 = time.perf_counter()
    obs = task.reset(seed, cameras=wanted, size=size)
    t_render += time.perf_counter() - t0
    t = 0
    solved = False
    while t < length and rec.reason is None:
        rec.views.append(list(wanted))
        rec.chunk_starts.append(t)
        rec.chunk_stages.append(int(rec.max_reward))
        if on_query is not None:
            on_query(t)
        t0 = time.perf_counter()
        out = policy.act(Observation(images=obs["images"], qpos=obs["qpos"], step=t))
        t_policy += time.perf_counter() - t0
        actions = np.asarray(out.actions, dtype=np.float64)
        if actions.ndim != 2 or actions.shape[0] < 1 or actions.shape[1] != task.action_dim:
            raise EvalError(
                f"{type(policy).__name__}.act returned actions of shape {actions.shape}; expected "
                f"(T, {task.action_dim}) with T >= 1"
            )
        if ensemble is not None:
            ensemble.add(t, actions)
            todo = 1
        else:
            todo = min(len(actions), length - t)
        for i in range(todo):
            action = ensemble.action(t) if ensemble is not None else actions[i]
            if not np.isfinite(action).all():
                # MuJoCo would clamp an inf target to the actuator's range and run on: end it here.
                rec.reason = f"non-finite action (NaN or inf) from the policy at step {t}"
                break
            if frames is not None:
                record_frame(wanted)
            t0 = time.perf_counter()
            try:
                res = task.step(action)
            except Exception as e:  # noqa: BLE001  (a physics failure ends this episode, not the run)
                rec.reason = f"physics error at step {t}: {type(e).__name__}: {e}"
                t_phys += time.perf_counter() - t0
                break
            t_phys += time.perf_counter() - t0
            t += 1
            reason = _instability(task)
            if reason is not None:
                rec.reason = f"unstable at step {t}: {reason}"
                break
            rec.max_reward = max(rec.max_reward, float(res.reward))
            solved = solved or bool(res.success)
        if rec.reason is not None or t >= length:
            break
        wanted = list(views) if views else _next_views(task, out.next_views, policy)
        t0 = time.perf_counter()
        obs = task.observe(wanted, size)
        t_render += time.perf_counter() - t0
    if frames is not None and rec.reason is None:
        record_frame(wanted)  # the final state (not after a failure: it may not be renderable)
    rec.steps = t
    rec.success = solved and rec.reason is None
    rec.video_renders = video_renders
    rec.renders = task.renderer.renders - start_renders - video_renders
    rec.wall_time_s = round(time.perf_counter() - t_start, 4)
    rec.timing = {
        "physics_s": round(t_phys, 4),
        "rendering_s": round(t_render, 4),
        "policy_s": round(t_policy, 4),
        "video_s": round(t_video, 4),
    }
    return rec, frames


# -- many episodes --------------------------------------------------------------------------------------
def _read_partial(path: Path, header: dict) -> dict[int, dict]:
    """Finished episodes of an earlier run with the same settings, by seed; refuse other settings."""
    if not path.is_file():
        return {}
    lines = path.read_text().splitlines()
    try:
        old = json.loads(lines[0])["header"] if lines else None
    except (json.JSONDecodeError, KeyError, TypeError):
        old = None
    if old != header:
        diff = sorted(k for k in set(header) | set(old or {}) if (old or {}).get(k) != header.get(k))
        raise EvalError(
            f"{path} holds episodes of an evaluation with other settings "
            f"({', '.join(diff) or 'unreadable header'}); "
            "use another --out folder, or delete the file to start afresh"
        )
    done: dict[int, dict] = {}
    for line in lines[1:]:
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut short by the interruption: that episode reruns
        done[int(rec["seed"])] = rec
    return done


def _append(path: Path, obj: dict) -> None:
    import os

    with path.open("a") as f:
        f.write(json.dumps(obj, allow_nan=False) + "\n")
        f.flush()
        os.fsync(f.fileno())


def evaluate(
    policy: Policy,
    task_id: str | None,
    seeds: Iterable[int],
    out_dir: str | Path,
    video: bool = False,
    views: str | Sequence[str] | None = None,
    progress: bool = True,
    temporal_ensemble: float | None = None,
    video_cameras: str | Sequence[str] | None = None,
    video_size: int | None = None,
    checkpoint: str | None = None,
    resume: bool = True,
    plot: bool = True,
) -> dict:
    """Evaluate ``policy`` on ``task_id`` from each of ``seeds``; write and return eval.json.

    Args:
        policy: a :class:`~maeselect.contract.Policy` (CheckpointPolicy, ExpertPolicy, ...).
        task_id: the task; None takes ``policy.task``.
        seeds: initial states, the same for every method; refused if they overlap the policy's
            ``train_seeds``.
        out_dir: gets eval.json, episodes.jsonl (finished episodes, for resuming), views.png and,
            with ``video``, videos/seed_<seed>.mp4.
        views: ``"select"``, a camera list or ``"a,b"`` forced on every chunk (see
            :func:`check_compatible`); None for the policy's own views.
        video_cameras: cameras side by side in the videos: default the policy's cameras (its
            candidate views), ``"all"`` for every task camera, or a list.
        temporal_ensemble: ACT's k to query every step and ensemble chunks; None (default) off.
            With MAE-Select the view then follows the selector's choice at every step.
        checkpoint: the checkpoint path to report (default ``policy.checkpoint`` when it has one).
        resume: reuse finished episodes of an earlier run with the same settings in ``out_dir``.
        plot: draw views.png.
    Returns:
        The eval.json content (see :func:`maeselect.eval.report.summarize`).
    """
    task_id = task_id or getattr(policy, "task", None)
    if not task_id:
        raise EvalError("the task is unknown: the policy names none (pass --task / task_id)")
    task = registry.make(task_id)
    try:
        forced = check_compatible(policy, task, views)
        seeds = check_seeds(policy, seeds)
        if temporal_ensemble is not None and (not math.isfinite(temporal_ensemble) or temporal_ensemble < 0):
            raise EvalError(f"--temporal-ensemble k must be >= 0; got {temporal_ensemble}")
        vcams = _video_cameras(policy, task, video_cameras) if video else None
        selecting = bool(getattr(policy, "selecting", False))
        if forced is not None:
            mode, shown = "forced", forced
        elif selecting:
            mode, shown = "select", "select"
        else:
            mode, shown = "fixed", list(getattr(policy, "views", None) or policy.cameras)
        header = {
            "task": task.task_id,
            "method": str(getattr(policy, "method", type(policy).__name__)),
            "checkpoint": str(checkpoint) if checkpoint is not None else getattr(policy, "checkpoint", None),
            "views": shown,
            "views_mode": mode,
            "cameras": list(policy.cameras),
            "image_size": int(policy.image_size),
            "chunk_size": int(policy.chunk_size),
            "temporal_ensemble": temporal_ensemble,
            "video": vcams,
        }
        if vcams:  # only then: evaluations without video keep the header they always had
            header["video_size"] = int(video_size or VIDEO_SIZE)
        header = json.loads(json.dumps(header))
        out = Path(out_dir)
        _prepare_out(out)
        partial = out / EPISODES_FILE
        if not resume and partial.exists():
            partial.unlink()
        done = _read_partial(partial, header)
        if not partial.exists():
            _append(partial, {"header": header})
        records = {s: done[s] for s in seeds if s in done}
        bar = _progress(len(seeds), len(records), progress)
        complete = False

        def status(seed: int, t: int = 0) -> None:
            if bar is not None:
                n = len(records)
                k = sum(r["success"] for r in records.values())
                rate = f"{100 * k / n:.0f}%" if n else "-"
                bar.set_postfix_str(f"success {k}/{n} ({rate}), seed {seed} step {t}/{task.episode_len}")

        try:
            for seed in seeds:
                if seed in records:
                    continue
                rec, frames = run_episode(
                    policy,
                    task,
                    seed,
                    forced,
                    vcams,
                    video_size,
                    temporal_ensemble,
                    on_query=lambda t, s=seed: status(s, t),
                )
                if frames is not None:
                    from maeselect.eval.video import write_video

                    rel = f"{VIDEO_DIR}/seed_{seed}.mp4"
                    write_video(out / rel, frames, fps=task.fps)
                    rec.video = rel
                records[seed] = asdict(rec)
                _append(partial, records[seed])
                if bar is not None:
                    status(seed, task.episode_len)
                    bar.update(1)
            complete = True
        finally:
            if bar is not None:
                bar.close()
            ordered = [records[s] for s in seeds if s in records]
            result = report_lib.summarize(ordered, task=task, header=header, complete=complete)
            if complete and plot and ordered:
                from maeselect.eval.plots import plot_views

                plot_views(
                    ordered,
                    list(policy.cameras),
                    out / PLOT_FILE,
                    episode_len=task.episode_len,
                    title=f"{task.task_id} · {header['method']}",
                )
                result["plot"] = PLOT_FILE
            # A partial eval.json (complete: false) when interrupted; the jsonl resumes the run.
            if ordered:
                report_lib.write_json(out / REPORT_FILE, result)
        return result
    finally:
        task.close()


def _prepare_out(out: Path) -> None:
    """Create ``out`` and prove it writable before the first episode (EvalError naming it otherwise)."""
    import os

    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write_probe.{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise EvalError(f"output folder {out} is not writable ({e.strerror or e}); choose another --out") \
            from e


def _video_cameras(policy, task: Task, spec) -> list[str]:
    if spec is None:
        return [c for c in policy.cameras if c in task.cameras]
    if isinstance(spec, str):
        spec = list(task.cameras) if spec == "all" else [s.strip() for s in spec.split(",") if s.strip()]
    try:
        return task.check_cameras(spec)
    except ValueError as e:
        raise EvalError(f"--video-cameras: {e}") from e


def _progress(total: int, initial: int, enabled: bool):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc="eval", unit="ep", dynamic_ncols=True)
