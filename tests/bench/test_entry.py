"""bench/ is one package with one entry point: ``python -m bench`` lists every tool, each listed tool
is a module with ``main(argv)``, and no file under bench/ edits ``sys.path`` or computes a root."""

from __future__ import annotations

import ast
import importlib
import inspect
import re
import subprocess
import sys

import pytest

from bench.__main__ import GROUPS, TOOLS
from bench.__main__ import main as bench_main
from bench.paths import ROOT

BENCH = ROOT / "bench"
SOURCES = sorted(p for p in BENCH.rglob("*.py") if ".venv" not in p.parts)


def test_help_lists_every_tool_with_one_line():
    for flag in ([], ["--help"]):
        done = subprocess.run(
            [sys.executable, "-m", "bench", *flag], cwd=ROOT, capture_output=True, text=True, timeout=60
        )
        assert done.returncode == 0, done.stderr
        lines = done.stdout.splitlines()
        for name in TOOLS:
            (line,) = [x for x in lines if re.match(rf"\s+{name}\s", x)]
            summary = line.split(name, 1)[1].strip()
            assert summary and not summary.startswith("("), f"{name}: no one-line summary in {line!r}"
    # The tools the benchmarks are run with, by name (view_invariance and view_visibility included).
    for name in ("reproduce", "perf", "plateau", "view_invariance", "view_visibility", "gpu_run", "cpu_rows"):
        assert name in TOOLS


def test_an_unknown_tool_names_the_valid_ones(capsys):
    assert bench_main(["nope"]) == 2
    err = capsys.readouterr().err
    assert "'nope'" in err and "reproduce" in err and "perf" in err


@pytest.mark.parametrize("name", sorted(TOOLS))
def test_every_listed_tool_imports_and_has_main(name):
    module = importlib.import_module(TOOLS[name])
    assert callable(getattr(module, "main", None)), f"{TOOLS[name]} has no main"
    params = list(inspect.signature(module.main).parameters)
    assert params[:1] == ["argv"], f"{TOOLS[name]}.main takes {params}, not (argv)"


def test_a_tool_runs_through_the_entry_point(capsys):
    """A real tool end to end through the dispatcher: report prints the tables it finds."""
    assert bench_main(["report"]) == 0
    assert "|" in capsys.readouterr().out


def test_groups_hold_each_tool_once():
    names = [n for g in GROUPS.values() for n in g]
    assert len(names) == len(set(names)) == len(TOOLS)


def _path_edits(tree: ast.AST) -> list[int]:
    """Lines that change sys.path (insert, append, extend, assignment) or a hand-made root."""
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr == "path":
            if isinstance(node.value, ast.Name) and node.value.id == "sys":
                bad.append(node.lineno)
        call = isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
        if call and node.func.attr == "resolve":
            # Path(__file__).resolve(): a root derived from the file's own place
            inner = node.func.value
            if isinstance(inner, ast.Call) and any(
                isinstance(a, ast.Name) and a.id == "__file__" for a in inner.args
            ):
                bad.append(node.lineno)
    return bad


SIBLINGS = {p.stem for p in BENCH.glob("*.py")} | {p.stem for p in (BENCH / "peers" / "lerobot").glob("*.py")}


def _bare_sibling_imports(tree: ast.AST) -> list[int]:
    """Lines that import a bench module by its bare name (``import cpu_rows``, in a function too):
    that only worked with bench/ on sys.path; inside the package it is ``bench.<tool>``."""
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            bad += [node.lineno for a in node.names if a.name.split(".")[0] in SIBLINGS]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module.split(".")[0] in SIBLINGS:
                bad.append(node.lineno)
    return bad


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_bench_modules_import_each_other_through_the_package(path):
    lines = _bare_sibling_imports(ast.parse(path.read_text(), str(path)))
    assert not lines, f"{path.relative_to(ROOT)}: a bench module imported by its bare name at lines {lines}"


def test_the_checker_sees_a_path_edit():
    src = "import sys\nROOT = Path(__file__).resolve().parent\nsys.path.insert(0, 'x')\nprint(sys.argv)\n"
    assert _path_edits(ast.parse(src)) == [2, 3]  # sys.argv is not sys.path
    nested = "def f():\n    from filmstrip import labelled\n    import json\n    from bench import perf\n"
    assert _bare_sibling_imports(ast.parse(nested)) == [2]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_file_under_bench_edits_sys_path_or_computes_a_root(path):
    if path == BENCH / "paths.py":  # the one root
        return
    name = str(path.relative_to(ROOT))
    lines = _path_edits(ast.parse(path.read_text(), str(path)))
    assert not lines, f"{name}: sys.path or a hand-made root at lines {lines} (import bench.paths)"
