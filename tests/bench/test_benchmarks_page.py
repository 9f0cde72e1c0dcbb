"""BENCHMARKS.md is generated from the results JSON (bench/benchmarks.py), never edited by hand."""

from __future__ import annotations

from bench import benchmarks
from bench.paths import RESULTS, ROOT


def test_the_committed_benchmarks_page_is_what_its_generator_writes_today():
    """BENCHMARKS.md is generated; a hand edit, or a results file landed without regenerating, fails
    here (fix: .venv/bin/python -m bench.benchmarks)."""
    text = benchmarks.benchmarks_md(benchmarks.gather(RESULTS), RESULTS)
    assert (ROOT / "BENCHMARKS.md").read_text() == text, "BENCHMARKS.md is stale: python -m bench.benchmarks"
