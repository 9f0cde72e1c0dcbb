"""The README and docs/ keep their promises: every relative link resolves (anchors included), every
``python cli.py <command>`` they quote exists (and, for collect/eval/table, parses with the
command's own parser), and every repository path they quote (configs, scripts, sources) exists."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

import cli

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
REPO_DIRS = ("configs/", "scripts/", "bench/", "maeselect/", "tests/", "docs/")

LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")
COMMAND = re.compile(r"python cli\.py ([^`\n#|]*)")
DIRS = "|".join(re.escape(d) for d in REPO_DIRS)
PATH = re.compile(rf"(?<![\w./-])((?:{DIRS})[\w./<>*-]*\w)")


def ids(path: Path) -> str:
    return str(path.relative_to(ROOT))


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return {slug(m) for m in re.findall(r"^#+\s+(.*)$", text, flags=re.M)}


def test_readme_links_every_docs_page():
    linked = {m[0] for m in LINK.findall((ROOT / "README.md").read_text())}
    missing = [ids(p) for p in PAGES[1:] if ids(p) not in linked]
    assert not missing, f"README.md does not link {missing}"


@pytest.mark.parametrize("page", PAGES, ids=ids)
def test_relative_links_resolve(page):
    broken = []
    for target in (a or b for a, b in LINK.findall(page.read_text())):
        if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        if not dest.exists():
            broken.append(f"{target} (no {dest})")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target} (no heading #{anchor} in {ids(dest)})")
    assert not broken, f"{ids(page)}: broken links {broken}"


def _commands(page: Path) -> list[list[str]]:
    """The argument lists of every ``python cli.py ...`` in ``page``: one a line in code blocks
    (backslash continuations joined), and inline code spans joined when they wrap a line."""
    text = re.sub(r"\\\n\s*", " ", page.read_text())
    blocks = re.findall(r"```.*?```", text, flags=re.S)
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    spans = [m.replace("\n", " ") for m in re.findall(r"`([^`]+)`", prose)]
    found = [m for chunk in [*blocks, *spans] for m in COMMAND.findall(chunk)]
    return [shlex.split(m.replace("<", "").replace(">", "")) for m in found]


@pytest.mark.parametrize("page", PAGES, ids=ids)
def test_quoted_commands_exist_and_parse(page):
    from maeselect.eval.cli import build_parser as eval_parser
    from maeselect.eval.table import build_parser as table_parser
    from maeselect.sim.collect import _parser as collect_parser

    parsers = {"collect": collect_parser, "eval": eval_parser, "table": table_parser}
    for args in _commands(page):
        if not args or args[0] == "...":  # "python cli.py ..." stands for any command
            continue
        valid = list(cli.COMMANDS)
        assert args[0] in valid, f"{ids(page)} quotes 'python cli.py {args[0]}'; valid: {valid}"
        # A bare "python cli.py eval" in a sentence names the command; a longer one must parse.
        if args[0] in parsers and len(args) > 1 and "..." not in args:
            try:
                parsers[args[0]]().parse_args(args[1:])
            except SystemExit:
                pytest.fail(f"{ids(page)}: 'python cli.py {' '.join(args)}' does not parse")


@pytest.mark.parametrize("page", PAGES, ids=ids)
def test_quoted_repository_paths_exist(page):
    missing = []
    for path in sorted(set(PATH.findall(page.read_text()))):
        path = path.rstrip(".")
        if path.startswith("bench/results/") or "/." in path:  # what benchmarks and scripts build
            continue
        if "<" in path or "*" in path:  # a pattern such as configs/<task>_dp.yaml: something must match
            if not list(ROOT.glob(re.sub(r"<[^>]*>|\*+", "*", path))):
                missing.append(path)
        elif not (ROOT / path).exists():
            missing.append(path)
    assert not missing, f"{ids(page)} quotes paths that do not exist: {missing}"
