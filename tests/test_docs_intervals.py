"""Every success count the documentation quotes with an interval, written ``k/n [lo%, hi%]``, carries
the 95% Wilson interval of k out of n, rounded as the report rounds it. A reader compares rows by
these intervals, so a mistyped bound would change a conclusion."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from maeselect.eval.report import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
PAGES = [
    ROOT / "README.md",
    ROOT / "BENCHMARKS.md",
    *sorted((ROOT / "docs").rglob("*.md")),  # the history pages (docs/history/) too
]
QUOTED = re.compile(r"\b(\d+)/(\d+) \[(\d+)%, (\d+)%\]")


def quoted_intervals(text: str) -> list[tuple[int, str, str]]:
    """``(line, as written, as it should read)`` for every quoted interval that is not Wilson's."""
    wrong = []
    for m in QUOTED.finditer(text):
        k, n = int(m.group(1)), int(m.group(2))
        if n == 0 or k > n:
            want = "not a count out of n"
        else:
            lo, hi = wilson_interval(k, n)
            want = f"{k}/{n} [{lo:.0%}, {hi:.0%}]"
        if m.group(0) != want:
            wrong.append((text.count("\n", 0, m.start()) + 1, m.group(0), want))
    return wrong


def test_the_check_catches_a_wrong_bound():
    assert quoted_intervals("places 13/50 [16%, 40%] and 42/300 [11%, 18%]") == []
    assert quoted_intervals("places 42/300 [10%, 18%]") == [(1, "42/300 [10%, 18%]", "42/300 [11%, 18%]")]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_quoted_intervals_are_wilson_intervals(page):
    wrong = quoted_intervals(page.read_text())
    assert not wrong, f"{page.relative_to(ROOT)}: " + "; ".join(
        f"line {a}: {b} should read {c}" for a, b, c in wrong
    )
