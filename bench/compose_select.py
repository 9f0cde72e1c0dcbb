"""Build DP-Select from one-camera checkpoints (:mod:`maeselect.compose`), ready for the closed-loop
selector stage (``bench/selector_rollouts.py``).

    .venv/bin/python -m bench compose_select \\
        --ckpt top=repro/box_in_bin_screen/epochs16/runs/dp_top/version_0/checkpoints/last.ckpt \\
        --ckpt left=repro/box_in_bin_screen/epochs16/runs/dp_left/version_0/checkpoints/last.ckpt \\
        --out repro/box_in_bin_screen/epochs16/composed/dp_select_composed.ckpt

The selector gets the CPU size of ``bench/repro_cpu.yaml`` (``selector``) unless told otherwise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bench.paths import ROOT
from bench.reproduce import load_size_file
from maeselect.checkpoints import CheckpointError
from maeselect.compose import compose, save


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ckpt", action="append", required=True, help="camera=path, once per camera")
    ap.add_argument("--out", required=True, help="the composed checkpoint to write")
    ap.add_argument(
        "--size", default=str(ROOT / "bench" / "repro_cpu.yaml"), help="its `selector` sizes the selector"
    )
    ap.add_argument("--seed", type=int, default=0, help="seeds the fresh selector (0)")
    args = ap.parse_args(argv)
    ckpts = {}
    for item in args.ckpt:
        cam, sep, path = item.partition("=")
        if not sep or not cam or not path:
            ap.error(f"--ckpt {item!r}: give camera=path, e.g. --ckpt top=runs/dp_top/last.ckpt")
        ckpts[cam] = path
    # The size file's own ``base`` chain, as reproduce.py reads it (bench/repro_cpu_16ep.yaml names
    # no selector of its own).
    sizes = load_size_file(Path(args.size)).get("selector") or {}
    selector = {"class_path": "maeselect.models.selector.ViewSelector", "init_args": dict(sizes)}
    try:
        out = save(compose(ckpts, selector=selector, seed=args.seed), args.out)
    except CheckpointError as e:
        print(f"compose_select: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
