"""The statistics of every result: Wilson intervals, results pooled over training seeds, and paired
bootstrap intervals of the difference between two rows.

A row of a table is a method on a task over one or more *training seeds* (``seed_everything`` of
the training run), each evaluated on the same evaluation seeds (initial states). One training's
chance is large here (README, "One training's chance is large"), so a row pools its seeds and two
rows are compared on what they share: the same evaluation seeds, paired episode by episode.

The intervals come from scipy (``scipy.stats.binomtest(...).proportion_ci(method="wilson")``);
the two-level bootstrap draws its resamples with numpy's Generator, since scipy's bootstrap
resamples one level only (it checks the one-level case in the tests).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

BOOTSTRAP_METHOD = (
    "paired two-level percentile bootstrap: each row's training seeds resampled with replacement, "
    "then the evaluation episodes (the same indices for both rows)"
)


def wilson(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of the binomial proportion ``successes / n`` (no continuity correction).

    Well behaved at 0% and 100% (unlike the normal approximation): the bound at an end is exactly 0
    or 1. ``n = 0`` (nothing observed) gives ``(0.0, 1.0)``.
    """
    if isinstance(successes, bool) or isinstance(n, bool) or int(successes) != successes or int(n) != n:
        raise ValueError(f"successes and n must be integers; got successes={successes!r}, n={n!r}")
    successes, n = int(successes), int(n)
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n; got successes={successes}, n={n}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    if n == 0:
        return 0.0, 1.0
    from scipy.stats import binomtest  # scipy.stats costs half a second to import: only when used

    ci = binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    # Exact in theory at the ends; keep rounding noise (1e-17) out of reports that print 0% and 100%.
    lo = 0.0 if successes == 0 else min(max(float(ci.low), 0.0), 1.0)
    hi = 1.0 if successes == n else min(max(float(ci.high), 0.0), 1.0)
    return lo, hi


def _seed_label(seed) -> str:
    return "unknown" if seed is None else str(seed)


def pool(per_seed: list[dict]) -> dict:
    """One row's result pooled over its training seeds.

    Args:
        per_seed: one dict per training seed, ``{"seed": int | None, "successes": int,
            "n_episodes": int}`` and optionally ``"outcomes": list[bool]`` (per episode, in
            evaluation-seed order; when given it must agree with the counts). ``seed`` None is a
            training of unknown seed (an eval.json written before ``train_seed`` was recorded); at
            most one such item, since two could be the same training.
    Returns:
        ``{"train_seeds": [seed, ...], "per_seed": [item, ...], "successes": K, "n_episodes": N,
        "success_rate": K / N, "ci95": [lo, hi]}``: the Wilson interval of the pooled K / N, every
        episode of every seed counted once. ``per_seed`` keeps the items in the given order.
    """
    if not per_seed:
        raise ValueError("pool: no training seed to pool (per_seed is empty)")
    seen: set = set()
    k_total = n_total = 0
    for i, item in enumerate(per_seed):
        missing = [key for key in ("seed", "successes", "n_episodes") if key not in item]
        if missing:
            raise ValueError(
                f"pool: per_seed[{i}] lacks {missing}; each item needs seed, successes, n_episodes"
            )
        seed, k, n = item["seed"], item["successes"], item["n_episodes"]
        if seed in seen:
            raise ValueError(
                f"pool: training seed {_seed_label(seed)} appears twice; each training counts once "
                "(two evaluations of one training are not two samples)"
            )
        seen.add(seed)
        if not (isinstance(k, int) and isinstance(n, int)) or n < 1 or not 0 <= k <= n:
            raise ValueError(
                f"pool: seed {_seed_label(seed)} has successes={k!r}, n_episodes={n!r}; "
                "need integers with 0 <= successes <= n_episodes and n_episodes >= 1"
            )
        outcomes = item.get("outcomes")
        if outcomes is not None and (len(outcomes) != n or sum(map(bool, outcomes)) != k):
            raise ValueError(
                f"pool: seed {_seed_label(seed)}'s outcomes ({sum(map(bool, outcomes))}/"
                f"{len(outcomes)}) disagree with successes/n_episodes ({k}/{n})"
            )
        k_total += k
        n_total += n
    lo, hi = wilson(k_total, n_total)
    return {
        "train_seeds": [item["seed"] for item in per_seed],
        "per_seed": [dict(item) for item in per_seed],
        "successes": k_total,
        "n_episodes": n_total,
        "success_rate": k_total / n_total,
        "ci95": [lo, hi],
    }


def _outcome_matrix(name: str, row: Mapping[int, Sequence[bool]]) -> np.ndarray:
    """(S, E) float array of one row's outcomes, S training seeds by E evaluation episodes."""
    if not row:
        raise ValueError(f"paired_bootstrap_diff: row {name} has no training seed")
    lengths = {seed: len(outcomes) for seed, outcomes in row.items()}
    if len(set(lengths.values())) != 1:
        raise ValueError(
            f"paired_bootstrap_diff: row {name}'s training seeds have different episode counts {lengths}; "
            "every seed must be evaluated on the same evaluation seeds"
        )
    if next(iter(lengths.values())) == 0:
        raise ValueError(f"paired_bootstrap_diff: row {name} has no episodes")
    return np.array([[float(bool(o)) for o in outcomes] for outcomes in row.values()])


def paired_bootstrap_diff(
    a: dict[int, list[bool]],
    b: dict[int, list[bool]],
    *,
    n_resamples: int = 10000,
    seed: int = 0,
    confidence: float = 0.95,
) -> dict:
    """The pooled success rate of row ``a`` minus that of row ``b``, with a paired bootstrap interval.

    Args:
        a, b: training seed -> per-episode outcomes, every list on the SAME evaluation seeds in the
            same order (episode j of every list started from one initial state).
        n_resamples: bootstrap resamples.
        seed: seeds the resampling, so the interval is reproducible.
    Returns:
        ``{"diff": pooled rate of a - pooled rate of b, "ci95": [lo, hi], "n_resamples",
        "method", "n_train_seeds": [S_a, S_b], "n_episodes": E}``.

    Each resample draws S_a of a's training seeds and S_b of b's with replacement (each row its
    own: they are different trainings), then E episode indices with replacement, the same ones for
    both rows (they are paired by evaluation seed), and takes the difference of the pooled rates.
    The interval is the percentile interval of those differences.
    """
    if n_resamples < 1:
        raise ValueError(f"paired_bootstrap_diff: n_resamples must be >= 1; got {n_resamples}")
    if not 0 < confidence < 1:
        raise ValueError(f"paired_bootstrap_diff: confidence must be in (0, 1); got {confidence}")
    xa, xb = _outcome_matrix("a", a), _outcome_matrix("b", b)
    if xa.shape[1] != xb.shape[1]:
        raise ValueError(
            f"paired_bootstrap_diff: row a has {xa.shape[1]} episodes per seed and row b {xb.shape[1]}; "
            "a paired comparison needs both rows on the same evaluation seeds"
        )
    (sa, e), sb = xa.shape, xb.shape[0]
    rng = np.random.default_rng(seed)
    # Multiplicities instead of index arrays: drawing k items with replacement from m is a
    # multinomial count per item, and the pooled rate is then one weighted sum per resample.
    wa = rng.multinomial(sa, np.full(sa, 1.0 / sa), size=n_resamples)  # (R, S_a)
    wb = rng.multinomial(sb, np.full(sb, 1.0 / sb), size=n_resamples)  # (R, S_b)
    we = rng.multinomial(e, np.full(e, 1.0 / e), size=n_resamples)  # (R, E), shared by both rows
    rate_a = np.einsum("rs,se,re->r", wa, xa, we) / (sa * e)
    rate_b = np.einsum("rs,se,re->r", wb, xb, we) / (sb * e)
    diffs = rate_a - rate_b
    alpha = (1 - confidence) / 2
    lo, hi = np.quantile(diffs, [alpha, 1 - alpha])
    # Sums of 0/1 weights divided by counts: round off float noise so that an always-1 row against an
    # always-0 row reads [1, 1], not [0.9999999999999998, 1].
    lo, hi = round(float(lo), 12), round(float(hi), 12)
    diff = float(xa.mean() - xb.mean())
    return {
        "diff": diff,
        "ci95": [lo, hi],
        "n_resamples": int(n_resamples),
        "method": BOOTSTRAP_METHOD,
        "n_train_seeds": [int(sa), int(sb)],
        "n_episodes": int(e),
    }
