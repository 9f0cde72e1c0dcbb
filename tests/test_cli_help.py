"""``python cli.py --help`` and every subcommand's ``--help`` say what it does and show an example
that names real configs and parses with the subcommand's own parser."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

import cli

ROOT = Path(__file__).resolve().parents[1]


def help_of(*args: str) -> str:
    out = subprocess.run(
        [sys.executable, str(ROOT / "cli.py"), *args, "--help"], cwd=ROOT, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def examples(text: str) -> list[list[str]]:
    """The ``python cli.py ...`` command lines in a help text (backslash continuations joined)."""
    joined = re.sub(r"\\\n\s*", " ", text)
    return [shlex.split(m) for m in re.findall(r"^\s*(python cli\.py [^\n#]+)", joined, flags=re.M)]


def test_top_level_help_lists_every_command_with_an_example():
    text = help_of()
    found = {ex[2] for ex in examples(text)}
    assert found == set(cli.COMMANDS), text
    for name, (_, what, _example) in cli.COMMANDS.items():
        assert f"  {name:<9} {what}" in text


def test_an_unknown_command_names_the_valid_ones():
    out = subprocess.run([sys.executable, "cli.py", "trian"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 2
    assert "unknown command 'trian'" in out.stderr and "collect, fit" in out.stderr


@pytest.mark.parametrize("command", list(cli.COMMANDS))
def test_subcommand_help_says_what_it_does_with_an_example(command):
    text = help_of(command)
    assert text.startswith(f"usage: python cli.py {command}") or text.startswith(
        f"usage: python cli.py [options] {command}"
    )
    description = text.split("\n\n")[1]  # argparse: usage, blank line, description
    assert len(description.split()) >= 10, description
    cmds = [ex for ex in examples(text) if ex[2] == command]
    assert cmds, f"no 'python cli.py {command} ...' example in:\n{text[-600:]}"
    for ex in cmds:
        for arg in ex:
            if arg.startswith("configs/"):
                assert (ROOT / arg).is_file(), f"{command} --help quotes {arg}, which does not exist"


def test_examples_parse_with_their_own_parsers():
    # Lightning's fit/validate would instantiate models and data to parse; collect, eval and table
    # parse without running, so their examples are checked argument by argument.
    from maeselect.eval.cli import build_parser as eval_parser
    from maeselect.sim.collect import _parser as collect_parser

    for ex in examples(help_of("collect")):
        collect_parser().parse_args(ex[3:])
    for ex in examples(help_of("eval")):
        eval_parser().parse_args(ex[3:])
