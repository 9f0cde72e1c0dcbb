"""What an evaluation reports: eval.json, Wilson intervals, reward-stage fractions and view counts.

At the paper's 50 trials one success is 2 points and the 95% interval of a 50% rate spans about
+-14 points, so every rate goes out with its Wilson score interval (well behaved at 0% and 100%,
unlike the normal approximation; scipy's, through :mod:`maeselect.eval.stats`). Files are written
atomically (temporary file, then os.replace), so a reader never sees half an eval.json.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path

from maeselect.eval import stats

Z95 = 1.959963984540054
"""The 97.5% quantile of the standard normal: a two-sided 95% interval."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``successes / n``; (0, 1) when n = 0.

    Kept for its callers: the interval is :func:`maeselect.eval.stats.wilson` (scipy's), at the
    two-sided confidence of the normal quantile ``z`` (``Z95``: 95%).
    """
    if z == Z95:
        return stats.wilson(successes, n)
    from scipy.stats import norm

    return stats.wilson(successes, n, confidence=float(2 * norm.cdf(z) - 1))


def view_label(views: Sequence[str]) -> str:
    """One chunk's camera set as a label: ``top`` or ``top+left``."""
    return "+".join(views)


def stage_fractions(max_rewards: Iterable[float], stage_names: Sequence[str]) -> dict[str, float]:
    """Fraction of episodes whose maximum reward reached each stage 1..len(stage_names).

    Stages replace each other (ACT's staged reward), so reaching stage k means max reward >= k.
    Returns stage name -> fraction, in stage order.
    """
    rewards = list(max_rewards)
    n = len(rewards)
    return {
        name: (sum(r >= k for r in rewards) / n if n else 0.0) for k, name in enumerate(stage_names, start=1)
    }


def view_counts(
    episode_views: Iterable[Sequence[Sequence[str]]],
    cameras: Sequence[str],
    episode_stages: Iterable[Sequence[int]] | None = None,
    stage_names: Sequence[str] = (),
) -> dict:
    """How often each camera was given to the policy, overall, per chunk index and per task phase.

    Args:
        episode_views: per episode, per chunk, the camera(s) rendered for the policy.
        cameras: the cameras to report (all of them appear, with 0 when never used).
        episode_stages: per episode, per chunk, the stage reached before the chunk (0 = none yet);
            None (records older than this field) leaves ``per_stage`` out.
        stage_names: the task's reward stages, naming phase k by the stage last reached.
    Returns:
        ``{"overall": {cam: n}, "per_chunk": [{cam: n} for chunk 0, 1, ...], "sets": {label: n},
        "per_stage": {phase: {cam: n}}}`` where ``sets`` counts whole camera sets (``top+left`` for a
        two-view baseline) and ``per_stage`` keys are ``start`` (nothing reached yet) or the name of
        the last stage reached (``grasped``: the chunks between the grasp and the next stage).
    """
    overall = Counter({c: 0 for c in cameras})
    sets: Counter = Counter()
    per_chunk: list[Counter] = []
    episode_views = list(episode_views)
    for chunks in episode_views:
        for i, views in enumerate(chunks):
            while len(per_chunk) <= i:
                per_chunk.append(Counter({c: 0 for c in cameras}))
            for v in views:
                overall[v] += 1
                per_chunk[i][v] += 1
            sets[view_label(views)] += 1
    out = {"overall": dict(overall), "per_chunk": [dict(c) for c in per_chunk], "sets": dict(sets)}
    if episode_stages is not None:
        phases = ["start", *stage_names]
        per_stage = {p: Counter({c: 0 for c in cameras}) for p in phases}
        for chunks, stages in zip(episode_views, episode_stages, strict=True):
            for views, k in zip(chunks, stages, strict=True):
                for v in views:
                    per_stage[phases[min(int(k), len(phases) - 1)]][v] += 1
        out["per_stage"] = {p: dict(c) for p, c in per_stage.items()}
    return out


def summarize(records: Sequence[dict], *, task, header: dict, complete: bool = True) -> dict:
    """The eval.json content for episode ``records`` of ``task`` evaluated with settings ``header``.

    ``records`` are the per-episode dicts of :func:`maeselect.eval.rollout.run_episode`, in seed
    order. Times are sums over the episodes (so a resumed evaluation reports its whole compute).
    """
    n = len(records)
    successes = sum(bool(r["success"]) for r in records)
    lo, hi = wilson_interval(successes, n)
    steps = sum(r["steps"] for r in records)
    renders = sum(r["renders"] for r in records)
    timing_keys = ("physics_s", "rendering_s", "policy_s", "video_s")
    timing = {k: round(sum(r["timing"].get(k, 0.0) for r in records), 3) for k in timing_keys}
    cameras = header.get("cameras") or list(task.cameras)
    return {
        "task": task.task_id,
        "method": header.get("method"),
        "checkpoint": header.get("checkpoint"),
        "views": header.get("views"),
        "views_mode": header.get("views_mode"),
        "cameras": cameras,
        "complete": complete,
        "n_episodes": n,
        "successes": successes,
        "success_rate": successes / n if n else 0.0,
        "ci95": [lo, hi],
        "mean_max_reward": sum(r["max_reward"] for r in records) / n if n else 0.0,
        "max_reward": task.max_reward,
        "stage_fractions": stage_fractions([r["max_reward"] for r in records], task.reward_stages),
        "view_counts": view_counts(
            [r["views"] for r in records],
            cameras,
            [r["chunk_stages"] for r in records] if all("chunk_stages" in r for r in records) else None,
            task.reward_stages,
        ),
        "renders": renders,
        "renders_per_step": renders / steps if steps else 0.0,
        "video_renders": sum(r.get("video_renders", 0) for r in records),
        "steps": steps,
        "episode_len": task.episode_len,
        "abnormal_episodes": sum(r.get("reason") is not None for r in records),
        "wall_time_s": round(sum(r["wall_time_s"] for r in records), 3),
        "timing": timing,
        "seeds": [r["seed"] for r in records],
        "settings": {k: header.get(k) for k in ("image_size", "chunk_size", "temporal_ensemble", "video")},
        "episodes": list(records),
    }


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes 0600; reports are meant to be read by others
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path: str | Path, obj) -> None:
    """Atomically write ``obj`` as indented JSON (NaN is not valid JSON: it is refused)."""
    atomic_write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def outcome(report: dict) -> dict:
    """An eval.json's closed-loop figures, without its episodes and timings: what a results file
    keeps of one evaluation (successes, n_episodes, success_rate, ci95, stage_fractions,
    view_counts)."""
    keys = ("successes", "n_episodes", "success_rate", "ci95", "stage_fractions", "view_counts")
    return {k: report[k] for k in keys}


def format_rate(report: dict) -> str:
    """``52% [38, 65]``: the success rate and its Wilson 95% interval, in percent."""
    lo, hi = report["ci95"]
    return f"{100 * report['success_rate']:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]"


def summary_lines(report: dict) -> list[str]:
    """A few human-readable lines about an eval.json (what the CLI prints)."""
    stages = ", ".join(f"{k} {100 * v:.0f}%" for k, v in report["stage_fractions"].items())
    views = ", ".join(f"{k} {v}" for k, v in report["view_counts"]["overall"].items())
    t = report["timing"]
    seed = f"  training seed {report['train_seed']}" if report.get("train_seed") is not None else ""
    return [
        f"task {report['task']}  method {report['method']}  views {report['views']}{seed}",
        f"success {report['successes']}/{report['n_episodes']} = {format_rate(report)}",
        f"stages reached: {stages}",
        f"views given to the policy (chunks): {views}; renders/step {report['renders_per_step']:.3f}",
        f"time {report['wall_time_s']:.1f} s (physics {t['physics_s']:.1f}, "
        f"rendering {t['rendering_s']:.1f}, policy {t['policy_s']:.1f}, video {t['video_s']:.1f})",
    ]
