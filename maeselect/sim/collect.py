"""Demonstration collection: replay each seed's scripted expert, record it, keep the successes.

For seeds ``S, S+1, ...`` an episode is: ``plan = task.expert_actions(seed)``, ``task.reset(seed)``,
then ``task.step(plan[t])`` for every t, recording the observation *before* action t (qpos, qvel,
frames of the requested cameras) and action t. An episode succeeds when ``task.success()`` holds at
any step. Failures are recorded in ``meta.json`` (seed and reason) and only written as episode files
with ``keep_failed``; collection goes on with further seeds until ``episodes`` successes, at most
``TRY_FACTOR * episodes`` seeds.

Determinism and resumption. The result of a seed depends on the seed only, so the dataset is a
function of the settings: the first ``episodes`` successful seeds from ``seed`` on. Workers run seeds
in parallel, but results are *committed in seed order* (episode renamed into place, then meta.json
rewritten), so at every instant the folder holds the outcome of a contiguous seed range. A killed run
(even SIGKILL) leaves that prefix plus hidden temporary files; rerunning the same command removes the
temporaries, skips the seeds already resolved (including recorded failures) and ends with exactly
the files an uninterrupted run writes. Only ever ``episodes`` successes are in flight or done, so no
surplus episode is produced. A folder collected with other settings is refused.

    python cli.py collect --task insertion --episodes 50 --out data/insertion --workers 2
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import fcntl
import importlib
import json
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import maeselect  # noqa: F401  (MUJOCO_GL before mujoco)
from maeselect.sim import episode_io, registry
from maeselect.sim.base import Task, TaskError

TRY_FACTOR = 3
"""At most ``TRY_FACTOR * episodes`` seeds are tried before collection gives up."""
META = "meta.json"
LOCK = ".collect.lock"
SETTINGS = ("task", "cameras", "image_size", "seed", "keep_failed", "compression")
"""meta.json keys that must match for a rerun to add to (or resume) a folder."""


class CollectError(RuntimeError):
    """Collection cannot go on: bad settings, unwritable folder, too many expert failures, dead worker."""


@dataclass
class EpisodeResult:
    """What a worker reports for one seed. ``tmp`` is the uncommitted episode file (or None)."""

    seed: int
    success: bool
    max_reward: float
    reason: str | None
    tmp: str | None
    seconds: float


@dataclass
class _Config:
    """Everything a worker needs; picklable (sent once to each spawned process)."""

    task_id: str
    task_spec: str
    cameras: list[str]
    image_size: int
    out_dir: str
    compression: str | None
    keep_failed: bool


# --------------------------------------------------------------------------------------------------
# One episode (runs in a worker process, or in the main process when workers == 1)

def record_episode(
    task: Task, seed: int, cameras: list[str], size: int
) -> tuple[episode_io.Episode, str | None]:
    """Replay the expert of ``seed`` on ``task`` and record it.

    Returns the episode (attrs filled in) and a failure reason (None when it succeeded).
    """
    # The plan first: an expert that simulates on the task's own model cannot disturb the reset.
    plan = np.asarray(task.expert_actions(seed), dtype=np.float64)
    if plan.shape != (task.episode_len, task.action_dim):
        raise CollectError(f"task {task.task_id!r}: expert_actions({seed}) has shape {plan.shape}; "
                           f"expected ({task.episode_len}, {task.action_dim})")
    obs = task.reset(seed, cameras, size)
    length = len(plan)
    qpos = np.empty((length, task.state_dim), np.float32)
    qvel = np.empty((length, task.state_dim), np.float32)
    images = {c: np.empty((length, size, size, 3), np.uint8) for c in cameras}
    if np.shape(obs["qpos"]) != (task.state_dim,):
        raise CollectError(f"task {task.task_id!r}: qpos has shape {np.shape(obs['qpos'])}; "
                           f"expected ({task.state_dim},)")
    success, max_reward, reason = False, 0.0, None
    for t in range(length):
        qpos[t], qvel[t] = obs["qpos"], obs["qvel"]
        for c in cameras:
            images[c][t] = obs["images"][c]
        # The observation after the last action is never recorded: do not render it.
        res = task.step(plan[t], cameras if t + 1 < length else (), size)
        success |= bool(res.success)
        max_reward = max(max_reward, float(res.reward))
        why = task.unstable()
        if why is not None:
            reason = f"simulation unstable at step {t}: {why}"
            length = t + 1
            break
        obs = res.obs
    if reason is None and not success:
        stages = ("nothing",) + tuple(task.reward_stages)
        stage = stages[int(max_reward)] if 0 <= int(max_reward) < len(stages) else str(max_reward)
        reason = f"expert did not succeed: max reward {max_reward:g}/{task.max_reward} (reached: {stage})"
    episode = episode_io.Episode(
        qpos=qpos[:length], qvel=qvel[:length], action=plan[:length].astype(np.float32),
        images={c: v[:length] for c, v in images.items()},
        attrs={"sim": True, "task": task.task_id, "seed": int(seed), "success": bool(reason is None),
               "max_reward": float(max_reward)},
    )
    return episode, reason


_WORKER: dict = {}


def _exit_with_parent(parent: int) -> None:
    # A SIGKILLed collector cannot stop its workers; they notice the reparenting and leave, so no
    # orphan keeps writing temporary files into a folder a rerun is cleaning.
    while True:
        time.sleep(0.2)
        if os.getppid() != parent:
            os._exit(1)


def _init_worker(config: _Config, in_process: bool = False) -> None:
    """Build the task once for this process (one reused Renderer renders every episode)."""
    if not in_process:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process handles Ctrl-C
        threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
        os.environ["MAESELECT_SKIP_TRITON_PRELOAD"] = "1"  # a worker only renders: no torch, no triton
    module, name = config.task_spec.split(":")
    task = getattr(importlib.import_module(module), name)()
    _WORKER.update(config=config, task=task)


def _run_seed(seed: int) -> EpisodeResult:
    """Record one seed and write its file to a temporary name when it is to be kept."""
    config: _Config = _WORKER["config"]
    task: Task = _WORKER["task"]
    t0 = time.perf_counter()
    episode, reason = record_episode(task, seed, config.cameras, config.image_size)
    tmp = None
    if reason is None or config.keep_failed:
        final = episode_io.episode_path(config.out_dir, seed)
        tmp = str(episode_io.write_episode_tmp(final, episode, config.compression))
    return EpisodeResult(seed, reason is None, episode.attrs["max_reward"], reason, tmp,
                         time.perf_counter() - t0)


class _InProcess:
    """The executor interface for ``workers == 1``: runs each seed when it is submitted."""

    def __init__(self, config: _Config):
        _init_worker(config, in_process=True)

    def submit(self, fn, *args) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args))
        except Exception as e:  # re-raised by fut.result() in the caller, as from a process
            fut.set_exception(e)
        return fut

    def shutdown(self) -> None:
        task = _WORKER.pop("task", None)
        if task is not None:
            task.close()


def _stop_pool(pool: cf.ProcessPoolExecutor) -> None:
    """Stop a pool now, running episodes included (shutdown() alone would wait for them)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # no public API for the processes
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


# --------------------------------------------------------------------------------------------------
# The folder: settings, records, resumption

class _Reporter:
    """Messages for the user; routed through the progress bar while one is shown."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.bar = None

    def log(self, msg: str) -> None:
        if self.bar is not None:
            self.bar.write(msg, file=sys.stderr)
        elif self.enabled:
            print(msg, file=sys.stderr)


def _task_info(task: str, cameras: list[str] | None) -> tuple[type[Task], str, list[str]]:
    """Resolve the task class (TaskError listing the valid ids) and validate the cameras.

    Uses class attributes only, so the main process of a parallel run never builds a scene.
    """
    cls = registry.task_class(task)
    spec = f"{cls.__module__}:{cls.__qualname__}"
    cams = list(cls.default_cameras) if cameras is None else list(cameras)
    if not cams:
        raise TaskError(f"no cameras given for task {task!r}; valid: {sorted(cls.cameras)}")
    bad = [c for c in cams if c not in cls.cameras]
    if bad:
        raise TaskError(f"unknown camera(s) {bad} for task {task!r}; valid: {sorted(cls.cameras)}")
    if len(set(cams)) != len(cams):
        raise TaskError(f"camera list {cams} names a camera twice")
    return cls, spec, cams


def _prepare_dir(out_dir: Path) -> None:
    """Create ``out_dir`` and prove it writable before any work."""
    if out_dir.exists() and not out_dir.is_dir():
        raise CollectError(f"output path {out_dir} exists and is not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f"{episode_io.TMP_PREFIX}probe.{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise CollectError(f"output folder {out_dir} is not writable: {e.strerror or e}") from e


def _lock(out_dir: Path):
    """Hold an exclusive lock on the folder (released by the kernel even when the process is killed)."""
    fh = open(out_dir / LOCK, "w")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError as e:
        fh.close()
        raise CollectError(f"another collect is writing into {out_dir}; wait for it or use another --out") \
            from e
    return fh


def _describe(settings: dict) -> str:
    return ", ".join(f"{k}={settings[k]!r}" for k in SETTINGS if k in settings)


def _same(key: str, old, new) -> bool:
    # Camera order is the view order of a dataset, not part of the files: compare the sets.
    if key == "cameras" and isinstance(old, list):
        return sorted(old) == sorted(new)
    return old == new


def _load_meta(out_dir: Path, wanted: dict) -> dict | None:
    """The folder's meta.json (None when absent); refuse when its settings differ from ``wanted``."""
    path = out_dir / META
    if path.exists():
        try:
            meta = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise CollectError(f"{path} is not readable JSON ({e}); move it away or use another --out") from e
        if not isinstance(meta, dict) or "task" not in meta:
            raise CollectError(f"{path} is not a collection meta.json; move it away or use another --out")
        old = {k: meta.get(k) for k in SETTINGS}
        source = str(path)
    else:
        files = episode_io.episode_files(out_dir)
        if not files:
            return None
        # Episode files without meta.json (copied by hand?): their own attributes are the settings.
        first = next(iter(files.values()))
        try:
            old = episode_io.episode_settings(first)
        except (OSError, KeyError) as e:
            raise CollectError(f"{out_dir} holds {first.name}, which is not a readable episode ({e}), "
                               f"and no {META}; use another --out") from e
        meta, source = None, f"the episode files of {out_dir}"
    diff = [k for k in SETTINGS if k in old and not _same(k, old[k], wanted[k])]
    if diff:
        raise CollectError(
            f"{out_dir} was collected with other settings (differing: {', '.join(diff)}):\n"
            f"  in {source}: {_describe(old)}\n"
            f"  requested: {_describe(wanted)}\n"
            f"  use the same settings to resume or extend it, or another --out")
    return meta


class _Records:
    """Resolved seeds: seed -> {success, reason, max_reward, kept (a file exists)}."""

    def __init__(self) -> None:
        self.by_seed: dict[int, dict] = {}

    def add(self, seed: int, success: bool, reason: str | None, max_reward: float, kept: bool) -> None:
        self.by_seed[seed] = {"success": bool(success), "reason": reason, "max_reward": float(max_reward),
                              "kept": bool(kept)}

    def __contains__(self, seed: int) -> bool:
        return seed in self.by_seed

    def success(self, seed: int) -> bool:
        return self.by_seed[seed]["success"]


def _scan(out_dir: Path, meta: dict | None, wanted: dict, cls: type[Task], report: _Reporter) -> _Records:
    """Rebuild the resolved seeds from meta.json's failures and the episode files that verify."""
    records = _Records()
    reasons = {}
    if meta is not None:
        for f in meta.get("failures", []):
            reasons[int(f["seed"])] = f.get("reason")
            if not f.get("kept", False):  # kept failures are re-read from their files below
                records.add(int(f["seed"]), False, f.get("reason"), f.get("max_reward", 0), False)
    for seed, path in episode_io.episode_files(out_dir).items():
        problems = episode_io.verify_episode(path, task=wanted["task"], cameras=wanted["cameras"],
                                             image_size=wanted["image_size"], state_dim=cls.state_dim,
                                             action_dim=cls.action_dim)
        if problems:
            bad = path.with_name(path.name + ".bad")
            os.replace(path, bad)
            report.log(f"warning: {path.name} is not a valid episode ({'; '.join(problems)}); "
                       f"moved to {bad.name}, seed {seed} is collected again")
            continue
        attrs = episode_io.read_episode_attrs(path)
        success = bool(attrs.get("success"))
        reason = None if success else reasons.get(seed, "expert did not succeed")
        records.add(seed, success, reason, attrs.get("max_reward", 0), True)
    return records


def _meta(wanted: dict, cls: type[Task], episodes: int, records: _Records, end: int, complete: bool) -> dict:
    """meta.json content; ``[seed, end)`` is the resolved prefix of seeds."""
    tried = end - wanted["seed"]
    successes = sum(records.success(s) for s in range(wanted["seed"], end))
    return {
        **{k: wanted[k] for k in SETTINGS},
        "fps": int(cls.fps),
        "episode_len": int(cls.episode_len),
        "state_dim": int(cls.state_dim),
        "action_dim": int(cls.action_dim),
        "max_reward": int(cls.max_reward),
        "reward_stages": list(cls.reward_stages),
        "episodes_requested": int(episodes),
        "num_episodes": sum(r["kept"] for r in records.by_seed.values()),
        "seeds": sorted(s for s, r in records.by_seed.items() if r["kept"]),
        "failures": [{"seed": s, "reason": r["reason"], "max_reward": r["max_reward"], "kept": r["kept"]}
                     for s, r in sorted(records.by_seed.items()) if not r["success"]],
        "seeds_tried": tried,
        "expert_success_rate": round(successes / tried, 4) if tried else None,
        "complete": bool(complete),
        "layout": "ACT: /observations/qpos, /observations/qvel, /observations/images/<camera>, /action; "
                  "attrs sim, task, seed, success",
    }


# --------------------------------------------------------------------------------------------------
# The collection loop

def collect(
    task: str,
    out_dir: str | Path,
    episodes: int,
    cameras: list[str] | None = None,
    image_size: int = 96,
    seed: int = 0,
    workers: int = 1,
    keep_failed: bool = False,
    compression: str | None = None,
    progress: bool = True,
) -> dict:
    """Collect ``episodes`` successful expert demonstrations of ``task`` into ``out_dir``.

    Args:
        task: registered task id.
        out_dir: folder for ``episode_XXXXXX.hdf5`` (XXXXXX = seed) and ``meta.json``.
        episodes: number of successful episodes wanted.
        cameras: public camera names; default ``task.default_cameras``.
        image_size: side of the square frames.
        seed: first seed; seeds ``seed, seed+1, ...`` are tried in order.
        workers: parallel processes (spawned, so a calling script needs the ``if __name__ ==
            "__main__":`` guard; each worker builds the task and its renderer once).
        keep_failed: also write failed episodes (attribute ``success=False``); they do not count.
        compression: ``None``, ``"lzf"`` or ``"gzip"`` for the frames.
        progress: show a progress bar and messages on stderr.

    Returns:
        The content of ``meta.json``.

    Raises:
        TaskError: unknown task id or camera (the message lists the valid ones).
        CollectError: bad option, unwritable folder, folder of other settings, too many expert
            failures, a dead worker, Ctrl-C.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise CollectError(f"episodes must be a positive integer, got {episodes!r}")
    if isinstance(image_size, bool) or not isinstance(image_size, int) or image_size < 8:
        raise CollectError(f"image_size must be an integer >= 8, got {image_size!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise CollectError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise CollectError(f"workers must be a positive integer, got {workers!r}")
    if compression not in episode_io.COMPRESSIONS:
        raise CollectError(f"unknown compression {compression!r}; valid: None, 'lzf', 'gzip'")
    cls, spec, cams = _task_info(task, cameras)
    out_dir = Path(out_dir)
    _prepare_dir(out_dir)
    wanted = {"task": task, "cameras": cams, "image_size": image_size, "seed": seed,
              "keep_failed": bool(keep_failed), "compression": compression}
    report = _Reporter(progress)
    lock = _lock(out_dir)
    try:
        meta = _load_meta(out_dir, wanted)
        if meta is not None:
            wanted["cameras"] = list(meta.get("cameras") or cams)  # keep the recorded view order
        stray = episode_io.clean_temp_files(out_dir)
        if stray:
            report.log(f"removed {len(stray)} temporary file(s) left by an interrupted run in {out_dir}")
        records = _scan(out_dir, meta, wanted, cls, report)
        config = _Config(task, spec, wanted["cameras"], image_size, str(out_dir), compression,
                         bool(keep_failed))
        return _run(config, cls, episodes, workers, wanted, records, report)
    finally:
        episode_io.clean_temp_files(out_dir)  # also what a terminated worker was writing
        lock.close()


def _run(config: _Config, cls: type[Task], episodes: int, workers: int, wanted: dict, records: _Records,
         report: _Reporter) -> dict:
    out_dir, meta_path = Path(config.out_dir), Path(config.out_dir) / META
    start = wanted["seed"]
    max_seed = start + TRY_FACTOR * episodes
    ptr, ok = start, 0  # [start, ptr) is the committed prefix, holding ``ok`` successes
    while ptr in records and ok < episodes:
        ok += records.success(ptr)
        ptr += 1

    def save(complete: bool) -> dict:
        meta = _meta(wanted, cls, episodes, records, ptr, complete)
        episode_io.write_json_atomic(meta_path, meta)
        return meta

    if ok >= episodes:
        report.log(f"{out_dir} already holds {ok} successful episodes ({episodes} requested); nothing to do")
        return save(True)
    in_process = workers == 1
    if not in_process and getattr(mp.current_process(), "_inheriting", False):
        raise CollectError("collect(workers > 1) was called while a spawned worker imported the main module; "
                           "call it under `if __name__ == '__main__':` (multiprocessing's spawn rule)")
    save(False)
    if report.enabled:
        from tqdm import tqdm

        report.bar = tqdm(total=episodes, initial=ok, desc=f"collect {config.task_id}", unit="ep",
                          file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
    pending: dict[cf.Future, int] = {}
    buffered: dict[int, EpisodeResult] = {}
    pool = _InProcess(config) if in_process else cf.ProcessPoolExecutor(
        max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_init_worker, initargs=(config,))
    next_seed, t0, seconds, clean_exit = ptr, time.perf_counter(), [], False
    try:
        while ok < episodes:
            # Never start more seeds than could still be needed if all in flight succeed: no surplus
            # episode is ever written, so the folder stays a function of the settings.
            optimistic = ok + sum(r.success for r in buffered.values()) + len(pending)
            while len(pending) < workers and optimistic < episodes and next_seed < max_seed:
                if next_seed not in records and next_seed not in buffered:
                    try:
                        pending[pool.submit(_run_seed, next_seed)] = next_seed
                    except BrokenProcessPool as e:
                        raise CollectError(f"a worker process died ({e}); the episodes committed so far "
                                           f"are kept: rerun the same command to resume") from e
                    optimistic += 1
                next_seed += 1
            if not pending and ptr not in buffered and ptr not in records:
                raise CollectError(
                    f"the {config.task_id!r} expert succeeded on only {ok} of {ptr - start} seeds "
                    f"({start}..{ptr - 1}); {episodes} episodes were requested and at most "
                    f"{TRY_FACTOR}x as many seeds are tried; the failures are listed in {meta_path}")
            if pending:
                done, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
                for fut in sorted(done, key=pending.get):
                    s = pending.pop(fut)
                    buffered[s] = _result(fut, s, config.task_id)
                    seconds.append(buffered[s].seconds)
            # Commit in seed order, so that the folder always holds a contiguous prefix of results.
            while ok < episodes and (ptr in buffered or ptr in records):
                if ptr in buffered:
                    res = buffered.pop(ptr)
                    if res.tmp is not None:
                        episode_io.commit(res.tmp, episode_io.episode_path(out_dir, ptr))
                    records.add(ptr, res.success, res.reason, res.max_reward, res.tmp is not None)
                    if not res.success:
                        report.log(f"seed {ptr}: {res.reason}")
                gained = records.success(ptr)
                ok += gained
                ptr += 1
                save(ok >= episodes)
                if report.bar is not None:
                    tried = ptr - start
                    report.bar.set_postfix_str(f"expert ok {ok}/{tried}, {tried - ok} failed", refresh=False)
                    report.bar.update(gained)
        clean_exit = True
    except KeyboardInterrupt:
        raise CollectError(f"interrupted: {ok} of {episodes} episodes are in {out_dir}; rerun the same "
                           f"command to resume") from None
    finally:
        if report.bar is not None:
            report.bar.close()
            report.bar = None
        if in_process:
            pool.shutdown()
        elif clean_exit:
            pool.shutdown(wait=True)
        else:
            _stop_pool(pool)
        for res in buffered.values():  # finished but past the end, or not reached by the commit
            if res.tmp:
                Path(res.tmp).unlink(missing_ok=True)
    meta = save(True)
    fails = [s for s in range(start, ptr) if not records.success(s)]
    per = f", {np.mean(seconds):.1f} s per episode and worker" if seconds else ""
    report.log(f"collected {ok} episodes of {config.task_id!r} into {out_dir} in "
               f"{time.perf_counter() - t0:.0f} s{per}; expert failures: {len(fails)} of {ptr - start} seeds"
               + (f" {fails}" if fails else ""))
    return meta


def _result(fut: cf.Future, seed: int, task_id: str) -> EpisodeResult:
    """A finished future's result, with errors turned into CollectError naming the seed."""
    try:
        return fut.result()
    except BrokenProcessPool as e:
        raise CollectError(f"a worker process died while collecting seed {seed} ({e}); the episodes "
                           f"committed so far are kept: rerun the same command to resume") from e
    except (CollectError, TaskError) as e:
        raise CollectError(f"seed {seed}: {e}") from e
    except Exception as e:
        raise CollectError(f"collecting seed {seed} of task {task_id!r} failed: {type(e).__name__}: {e}") \
            from e


# --------------------------------------------------------------------------------------------------
# Command line

def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python cli.py collect",
        description="Record demonstrations: run the task's scripted expert from each seed on and keep\n"
        "the successful episodes as ACT-layout HDF5 files (episode_*.hdf5) plus meta.json in --out.\n"
        "A rerun of the same command resumes.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  python cli.py collect --task box_in_bin --episodes 50 --out data/box_in_bin "
        "--workers 2",
    )
    p.add_argument("--task", required=True, help=f"task id: {', '.join(sorted(registry.TASKS))}")
    p.add_argument("--episodes", type=int, required=True, help="successful episodes to collect")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--cameras", default=None, help="comma-separated camera names (default: the task's two)")
    p.add_argument("--image-size", type=int, default=96, help="square frame side in pixels (default 96)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--workers", type=int, default=1, help="parallel processes (default 1)")
    p.add_argument("--keep-failed", action="store_true", help="also write failed episodes (success=False)")
    p.add_argument("--compression", choices=["lzf", "gzip"], default=None, help="compress the frames")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    """``python cli.py collect ...``; returns the exit status (errors print one line, no traceback)."""
    args = _parser().parse_args(argv)
    cameras = None if args.cameras is None else [c.strip() for c in args.cameras.split(",") if c.strip()]
    try:
        meta = collect(args.task, args.out, args.episodes, cameras=cameras, image_size=args.image_size,
                       seed=args.seed, workers=args.workers, keep_failed=args.keep_failed,
                       compression=args.compression, progress=not args.no_progress)
    except (TaskError, CollectError) as e:
        print(f"collect: error: {e}", file=sys.stderr)
        return 1
    rate = meta["expert_success_rate"]
    print(f"{meta['num_episodes']} episodes in {args.out}; expert success rate "
          f"{'n/a' if rate is None else f'{100 * rate:.1f}%'} over {meta['seeds_tried']} seeds; "
          f"{sum(1 for f in meta['failures'] if f['seed'] < meta['seed'] + meta['seeds_tried'])} failures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
