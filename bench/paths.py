"""The repository's folders as the benchmark tools use them: the one place a root is computed.

Tools import these instead of deriving a root from their own file, so moving a tool inside bench/
changes no path.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
RESULTS = ROOT / "bench" / "results"
# bench/reproduce.py's default work folder (data, runs, evaluations); the diagnostics reuse it.
WORK = ROOT / "repro"


def shown(path: Path) -> str:
    """``path`` relative to the repository root when it lies inside it, else as given (for JSON)."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)
