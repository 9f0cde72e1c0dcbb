"""The README and docs/ keep their promises: every relative link resolves (anchors included), every
``python cli.py <command>`` they quote exists (and, for collect/eval/table, parses with the
command's own parser), and every repository path they quote (configs, scripts, sources) exists.
The history pages (docs/history/) keep the notes as they were written: a path they quote may be gone
from the tree, but it must exist at a commit the page names in code (for example "as of commit
`2b64727`")."""

from __future__ import annotations

import re
import shlex
import subprocess
from fnmatch import fnmatch
from functools import cache
from pathlib import Path

import pytest

import cli

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
HISTORY = ROOT / "docs" / "history"
HASH = re.compile(r"`([0-9a-f]{7,40})`")  # a commit named in code, as history pages name theirs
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


def linked_from(page: Path) -> set[Path]:
    """The files ``page`` links to, resolved (anchors dropped)."""
    targets = (a or b for a, b in LINK.findall(page.read_text()))
    return {(page.parent / t.partition("#")[0]).resolve() for t in targets if not re.match(r"[a-z]+:", t)}


def test_readme_links_every_docs_page():
    # docs/history/ is linked through its index, which must link each of its pages.
    linked = linked_from(ROOT / "README.md")
    current = [p for p in PAGES[1:] if HISTORY not in p.parents or p == HISTORY / "README.md"]
    missing = [ids(p) for p in current if p not in linked]
    assert not missing, f"README.md does not link {missing}"
    index = HISTORY / "README.md"
    unlisted = [ids(p) for p in sorted(HISTORY.rglob("*.md")) if p != index and p not in linked_from(index)]
    assert not unlisted, f"{ids(index)} does not list {unlisted}"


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
    # A placeholder such as <task> or <the row's last.ckpt> stands for one argument.
    one_word = lambda m: re.sub(r"[\s'\"]+", "_", m.group(1))  # noqa: E731
    return [shlex.split(re.sub(r"<([^<>]*)>", one_word, m)) for m in found]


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


@cache
def files_at(commit: str) -> tuple[str, ...] | None:
    """Every file and folder of the tree at ``commit``; None where git or the commit is not here."""
    try:
        out = subprocess.run(
            ["git", "ls-tree", "-r", "-t", "--name-only", commit], cwd=ROOT, capture_output=True, text=True
        )
    except FileNotFoundError:
        return None
    return tuple(out.stdout.split()) if out.returncode == 0 else None


def exists(path: str, files: tuple[str, ...] | None = None) -> bool:
    """Whether ``path`` exists in the work tree (``files`` None) or among ``files``; a pattern such as
    configs/<task>_dp.yaml must match something."""
    # An unclosed placeholder ("bench/<file" of "bench/<file>") stands for anything too.
    pattern = re.sub(r"<[^>]*>?|\*+", "*", path) if "<" in path or "*" in path else None
    if files is None:
        return bool(list(ROOT.glob(pattern))) if pattern else (ROOT / path).exists()
    return any(fnmatch(f, pattern) for f in files) if pattern else path in files


@pytest.mark.parametrize("page", PAGES, ids=ids)
def test_quoted_repository_paths_exist(page):
    text = page.read_text()
    quoted = {p.rstrip(".") for p in PATH.findall(text)}
    # bench/results/ and dotted paths are what benchmarks and scripts build.
    built = {p for p in quoted if p.startswith("bench/results/") or "/." in p}
    missing = sorted(p for p in quoted - built if not exists(p))
    if missing and HISTORY in page.parents:
        named = sorted(set(HASH.findall(text)))
        assert named, f"{ids(page)} quotes {missing}, gone from the tree; name the commit that holds them"
        trees = [files for files in map(files_at, named) if files is not None]
        if not trees:
            pytest.skip(f"{ids(page)} quotes paths at commits {named}, which this clone lacks")
        missing = [p for p in missing if not any(exists(p, files) for files in trees)]
    assert not missing, f"{ids(page)} quotes paths that do not exist: {missing}"
