"""maeselect/eval/stats.py: Wilson intervals against published values, pooling over training seeds,
and the paired two-level bootstrap against scipy's one-level bootstrap."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import bootstrap

from maeselect.eval import stats
from maeselect.eval.report import wilson_interval


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        # Newcombe (1998), Statistics in Medicine 17:857-872, Table II, method 3 (score, no continuity
        # correction): the four worked examples.
        (81, 263, 0.2553, 0.3662),
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0, 0.1611),
        (1, 29, 0.0061, 0.1718),
    ],
)
def test_wilson_matches_published_intervals(k, n, lo, hi):
    assert stats.wilson(k, n) == pytest.approx((lo, hi), abs=5e-5)


def test_wilson_agrees_with_the_closed_form_and_its_edges():
    # The closed form the project used before scipy (report.py's), at every k of three n.
    z = 1.959963984540054
    for n in (1, 50, 150):
        for k in range(n + 1):
            p, z2 = k / n, z * z
            centre, half = p + z2 / (2 * n), z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
            want = ((centre - half) / (1 + z2 / n), (centre + half) / (1 + z2 / n))
            assert stats.wilson(k, n) == pytest.approx(want, abs=1e-12)
            assert wilson_interval(k, n) == stats.wilson(k, n)
    assert stats.wilson(0, 50)[0] == 0.0 and stats.wilson(50, 50)[1] == 1.0
    assert stats.wilson(0, 0) == (0.0, 1.0)
    lo90, hi90 = stats.wilson(26, 50, confidence=0.90)
    lo95, hi95 = stats.wilson(26, 50)
    assert lo95 < lo90 < 0.52 < hi90 < hi95
    for bad in ((6, 5), (-1, 5), (1.5, 5)):
        with pytest.raises(ValueError, match="successes"):
            stats.wilson(*bad)


def test_pool_counts_every_episode_of_every_seed_once():
    pooled = stats.pool(
        [
            {"seed": 0, "successes": 16, "n_episodes": 50},
            {"seed": 1, "successes": 12, "n_episodes": 50},
            {"seed": 2, "successes": 5, "n_episodes": 50, "outcomes": [True] * 5 + [False] * 45},
        ]
    )
    assert pooled["train_seeds"] == [0, 1, 2]
    assert (pooled["successes"], pooled["n_episodes"]) == (33, 150)
    assert pooled["success_rate"] == pytest.approx(0.22)
    # README quotes this row as 33/150 [16%, 29%].
    assert pooled["ci95"] == list(stats.wilson(33, 150))
    assert [round(100 * x) for x in pooled["ci95"]] == [16, 29]
    assert [s["successes"] for s in pooled["per_seed"]] == [16, 12, 5]


def test_pool_refuses_bad_input():
    with pytest.raises(ValueError, match="empty"):
        stats.pool([])
    with pytest.raises(ValueError, match="seed 3 appears twice"):
        stats.pool(
            [{"seed": 3, "successes": 1, "n_episodes": 2}, {"seed": 3, "successes": 0, "n_episodes": 2}]
        )
    with pytest.raises(ValueError, match=r"lacks \['n_episodes'\]"):
        stats.pool([{"seed": 0, "successes": 1}])
    with pytest.raises(ValueError, match="0 <= successes <= n_episodes"):
        stats.pool([{"seed": 0, "successes": 3, "n_episodes": 2}])
    with pytest.raises(ValueError, match="disagree"):
        stats.pool([{"seed": 0, "successes": 2, "n_episodes": 2, "outcomes": [True, False]}])


def _rows(rates_a, rates_b, n, rng):
    a = {s: list(rng.random(n) < r) for s, r in enumerate(rates_a)}
    b = {s: list(rng.random(n) < r) for s, r in enumerate(rates_b)}
    return a, b


def test_identical_rows_differ_by_zero():
    a, _ = _rows([0.3, 0.5, 0.4], [], 50, np.random.default_rng(1))
    got = stats.paired_bootstrap_diff(a, dict(a), n_resamples=2000)
    assert got["diff"] == 0.0
    assert got["ci95"][0] <= 0.0 <= got["ci95"][1]
    assert got["n_resamples"] == 2000 and "bootstrap" in got["method"]
    assert (got["n_train_seeds"], got["n_episodes"]) == ([3, 3], 50)


def test_always_against_never_is_one_without_doubt():
    got = stats.paired_bootstrap_diff({0: [True] * 20, 1: [True] * 20}, {5: [False] * 20}, n_resamples=500)
    assert got["diff"] == 1.0 and got["ci95"] == [1.0, 1.0]


def test_the_interval_narrows_with_more_episodes():
    rng = np.random.default_rng(2)
    widths = []
    for n in (20, 80, 320):
        a, b = _rows([0.4, 0.5], [0.3, 0.35], n, rng)
        lo, hi = stats.paired_bootstrap_diff(a, b, n_resamples=4000)["ci95"]
        widths.append(hi - lo)
    assert widths[0] > widths[1] > widths[2]
    assert widths[2] < 0.6 * widths[0]


def test_the_same_resampling_seed_gives_the_same_interval():
    a, b = _rows([0.4], [0.2], 50, np.random.default_rng(3))
    first = stats.paired_bootstrap_diff(a, b, n_resamples=1000, seed=7)
    assert stats.paired_bootstrap_diff(a, b, n_resamples=1000, seed=7) == first
    assert stats.paired_bootstrap_diff(a, b, n_resamples=1000, seed=8)["ci95"] != first["ci95"]


def test_one_training_seed_each_agrees_with_scipy_paired_bootstrap():
    """With one training seed a row, the two-level bootstrap is scipy's paired percentile bootstrap of
    the difference of means; the bounds agree within Monte-Carlo error (a few hundredths at 20000)."""
    rng = np.random.default_rng(4)
    x = rng.random(60) < 0.45
    y = (rng.random(60) < 0.5) & x | (rng.random(60) < 0.1)  # correlated with x, as paired rows are
    ours = stats.paired_bootstrap_diff({0: list(x)}, {0: list(y)}, n_resamples=20000, seed=0)
    ref = bootstrap(
        (x.astype(float), y.astype(float)),
        lambda u, v, axis=-1: u.mean(axis=axis) - v.mean(axis=axis),
        paired=True,
        vectorized=True,
        n_resamples=20000,
        method="percentile",
        random_state=np.random.default_rng(1),
    ).confidence_interval
    assert ours["diff"] == pytest.approx(x.mean() - y.mean())
    assert ours["ci95"][0] == pytest.approx(ref.low, abs=0.02)
    assert ours["ci95"][1] == pytest.approx(ref.high, abs=0.02)


def test_bootstrap_refuses_bad_input():
    with pytest.raises(ValueError, match="row a has no training seed"):
        stats.paired_bootstrap_diff({}, {0: [True]})
    with pytest.raises(ValueError, match="row b has no training seed"):
        stats.paired_bootstrap_diff({0: [True]}, {})
    with pytest.raises(ValueError, match="different episode counts"):
        stats.paired_bootstrap_diff({0: [True, False], 1: [True]}, {0: [True, True]})
    with pytest.raises(ValueError, match="same evaluation seeds"):
        stats.paired_bootstrap_diff({0: [True, False]}, {0: [True, True, False]})
    with pytest.raises(ValueError, match="no episodes"):
        stats.paired_bootstrap_diff({0: []}, {0: []})
    with pytest.raises(ValueError, match="n_resamples"):
        stats.paired_bootstrap_diff({0: [True]}, {0: [True]}, n_resamples=0)
