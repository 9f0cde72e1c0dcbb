"""maeselect command line.

    python cli.py fit --config configs/act_insertion.yaml     # Lightning CLI: fit/validate/test
    python cli.py collect --task box_in_bin --episodes 50 --out data/box_in_bin
    python cli.py eval --ckpt_path runs/.../last.ckpt --episodes 50 --out eval/box_in_bin
    python cli.py table eval/*
    python cli.py export --format lerobot --data data/box_in_bin --out exports/box_in_bin

Each subcommand lives in its own module; this file only dispatches, importing lazily so that
``collect`` does not pay for importing torch and Lightning.
"""

from __future__ import annotations

import importlib
import sys

import maeselect  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

COMMANDS = {
    "collect": "maeselect.sim.collect:main",
    "eval": "maeselect.eval.cli:main",
    "table": "maeselect.eval.table:main",
    "export": "maeselect.data.lerobot_export:main",
    # fit / validate / test / predict go to the Lightning CLI.
    "fit": "maeselect.train:main",
    "validate": "maeselect.train:main",
    "test": "maeselect.train:main",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        print("\ncommands: " + ", ".join(COMMANDS))
        return 0
    command = argv[0]
    if command not in COMMANDS:
        print(f"unknown command {command!r}; valid commands: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    module, name = COMMANDS[command].split(":")
    entry = getattr(importlib.import_module(module), name)
    # The Lightning CLI parses the subcommand itself; the others receive only their own arguments.
    rc = entry(argv) if module == "maeselect.train" else entry(argv[1:])
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
