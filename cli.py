"""maeselect command line: collect demonstrations, train, evaluate, tabulate.

Each subcommand lives in its own module; this file only dispatches, importing lazily so that
``collect`` and ``--help`` do not pay for importing torch and Lightning.
"""

from __future__ import annotations

import importlib
import os
import sys

import maeselect  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)
from maeselect import quiet

COMMANDS = {
    # name: (entry point, what it does, one example), in the order of a run.
    "collect": (
        "maeselect.sim.collect:main",
        "record demonstrations with a task's scripted expert (HDF5 episodes)",
        "python cli.py collect --task box_in_bin --episodes 50 --out data/box_in_bin",
    ),
    "fit": (
        "maeselect.train:main",
        "train from a config: MV-MAE pretraining (configs/mae/) or a policy",
        "python cli.py fit --config configs/box_in_bin_mae_select.yaml --config configs/cpu.yaml",
    ),
    "validate": (
        "maeselect.train:main",
        "the validation losses of a checkpoint, on the config's data",
        "python cli.py validate --config configs/box_in_bin_mae_select.yaml --ckpt_path runs/.../last.ckpt",
    ),
    "eval": (
        "maeselect.eval.cli:main",
        "closed-loop evaluation in simulation: eval.json, views.png, videos",
        "python cli.py eval --ckpt_path runs/.../last.ckpt --episodes 50 --out eval/box_in_bin --video",
    ),
    "table": (
        "maeselect.eval.table:main",
        "eval.json files as a Markdown table shaped like the paper's Table 1",
        "python cli.py table eval/* --out results.md",
    ),
    "export": (
        "maeselect.data.lerobot_export:main",
        "write demonstrations as a LeRobot v3.0 dataset (parquet + mp4)",
        "python cli.py export --format lerobot --data data/box_in_bin --out exports/box_in_bin",
    ),
}


def usage() -> str:
    lines = [
        "maeselect: active viewpoint selection (MAE-Select) for visuomotor imitation learning.",
        "",
        "usage: python cli.py COMMAND [options]     (python cli.py COMMAND --help lists its options)",
        "",
        "commands, in the order of a run:",
    ]
    for name, (_, what, example) in COMMANDS.items():
        lines += [f"  {name:<9} {what}", f"  {'':<9}   {example}"]
    lines += [
        "",
        "Errors end in a short message; --traceback (or MAESELECT_TRACEBACK=1) shows the whole traceback.",
        "A whole run at a tiny size on the CPU: make demo (about 10 minutes).",
    ]
    return "\n".join(lines)


TRACEBACK_FLAG = "--traceback"
"""Anywhere on the command line: errors raise with their whole traceback (as MAESELECT_TRACEBACK=1)
instead of ending in a short message."""


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if TRACEBACK_FLAG in argv:
        argv.remove(TRACEBACK_FLAG)
        os.environ["MAESELECT_TRACEBACK"] = "1"
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    command = argv[0]
    if command not in COMMANDS:
        print(f"unknown command {command!r}; valid commands: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    quiet.install()
    module, name = COMMANDS[command][0].split(":")
    entry = getattr(importlib.import_module(module), name)
    # The Lightning CLI parses the subcommand itself; the others receive only their own arguments.
    rc = entry(argv) if module == "maeselect.train" else entry(argv[1:])
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
