"""``python -m bench <tool> [args]``: run one benchmark tool; ``python -m bench`` lists them.

Every tool is a module of this package with ``main(argv: list[str] | None = None) -> int``; its
one-line summary is the first line of its docstring, read without importing it (the tools import
torch and MuJoCo, which a listing should not wait for). ``python -m bench <tool> --help`` gives a
tool's own options.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import re
import sys

WIDTH = 110  # of a listing line, as the code's

# The tools users run again, by what they are for. A one-off experiment is not listed here: it goes
# to docs/history/one-off-experiments.md with the commit that holds it.
GROUPS: dict[str, dict[str, str]] = {
    "tables": {
        "reproduce": "bench.reproduce",
        "cpu_rows": "bench.cpu_rows",
    },
    "speed": {
        "policy_speed": "bench.policy_speed",
        "loader_speed": "bench.loader_speed",
        "mae_speed": "bench.mae_speed",
        "sim_speed": "bench.sim_speed",
        "perf": "bench.perf",
        "train_profile": "bench.train_profile",
        "plateau": "bench.plateau",
        "gpu_run": "bench.gpu_run",
        "report": "bench.report",
    },
    "views": {
        "view_oracle": "bench.view_oracle",
        "view_schedule": "bench.view_schedule",
        "view_visibility": "bench.view_visibility",
        "headroom": "bench.headroom",
        "view_invariance": "bench.view_invariance",
        "image_reliance": "bench.image_reliance",
        "phase_error": "bench.phase_error",
        "filmstrip": "bench.filmstrip",
        "selector_rollouts": "bench.selector_rollouts",
        "compose_select": "bench.compose_select",
    },
    "tasks": {
        "expert_success": "bench.expert_success",
    },
    "LeRobot peer (bench/peers/lerobot; run with its venv: `make peers`)": {
        "lerobot_baseline": "bench.peers.lerobot.baseline",
        "lerobot_evaluate": "bench.peers.lerobot.evaluate",
        "lerobot_check_export": "bench.peers.lerobot.check_export",
        "lerobot_fixture": "bench.peers.lerobot.write_fixture",
    },
}
TOOLS: dict[str, str] = {name: module for group in GROUPS.values() for name, module in group.items()}


def summary(module: str, width: int = 80) -> str:
    """The first paragraph of ``module``'s docstring on one line of at most ``width`` characters,
    reST markup taken out, parsed from its source (the module is not run)."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        return "(missing: no such module)"
    with open(spec.origin) as f:
        doc = ast.get_docstring(ast.parse(f.read(), spec.origin))
    if not doc:
        return "(no docstring)"
    text = " ".join(doc.strip().split("\n\n")[0].split())
    text = re.sub(r":\w+:`([^`]*)`", r"\1", text).replace("``", "")
    return text if len(text) <= width else text[: width - 3].rsplit(" ", 1)[0] + "..."


def listing() -> str:
    """Every tool with its one-line summary, by group, as ``python -m bench`` prints it."""
    lines = ["usage: python -m bench <tool> [args]   (python -m bench <tool> --help: its options)", ""]
    width = max(map(len, TOOLS))
    for group, tools in GROUPS.items():
        lines.append(f"{group}:")
        lines += [
            f"  {name:<{width}}  {summary(module, WIDTH - width - 4)}" for name, module in tools.items()
        ]
        lines.append("")
    lines.append("bash bench/gpu.sh [--tiny]: the whole GPU check (speed, MV-MAE, perf, a medium table).")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(listing())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in TOOLS:
        print(f"python -m bench: no tool {name!r}; valid tools: {', '.join(TOOLS)}", file=sys.stderr)
        return 2
    # argparse names the program after argv[0]: make a tool's usage line the command that ran it.
    sys.argv = [f"python -m bench {name}", *rest]
    status = importlib.import_module(TOOLS[name]).main(rest)
    return int(status or 0)


if __name__ == "__main__":
    raise SystemExit(main())
