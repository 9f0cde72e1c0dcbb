"""Write a trained policy checkpoint as the demo's committed one: what evaluation reads, nothing else.

    .venv/bin/python demo_policy/slim.py RUN/checkpoints/last.ckpt [OUT]
    (OUT defaults to demo_policy/dp_select_box_in_cabinet.ckpt)

Kept: the weights (EMA included: they are buffers of the module), the hyper-parameters, maeselect's
policy record (spec, demonstration seeds, MV-MAE architecture) and the epoch; dropped: the optimiser
and scheduler states and the loops' progress, which only resuming needs and which make the file three
times larger. The training seed (``seed_everything``) is written too, read from the run's config.yaml
when the checkpoint predates ``cli.py fit`` writing it.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import torch
import yaml

KEEP = ("state_dict", "hyper_parameters", "maeselect", "epoch", "global_step", "pytorch-lightning_version")
HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "dp_select_box_in_cabinet.ckpt"


def slim(src: Path, out: Path) -> dict:
    ckpt = torch.load(src, map_location="cpu", weights_only=False)
    missing = [k for k in ("state_dict", "hyper_parameters", "maeselect") if k not in ckpt]
    if missing:
        raise SystemExit(f"{src} lacks {missing}: not a maeselect policy checkpoint")
    small = {k: ckpt[k] for k in KEEP if k in ckpt}
    seed = ckpt.get("seed_everything")
    for config in (src.parent / "config.yaml", src.parent.parent / "config.yaml"):
        if seed is None and config.is_file():
            seed = (yaml.safe_load(config.read_text()) or {}).get("seed_everything")
    if seed is not None:
        small["seed_everything"] = int(seed)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        torch.save(small, tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return small


def main(argv: list[str]) -> int:
    if not argv or len(argv) > 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    out = Path(argv[1]) if len(argv) == 2 else DEFAULT_OUT
    small = slim(Path(argv[0]), out)
    print(
        f"{out}: {out.stat().st_size / 2**20:.1f} MiB, epoch {small.get('epoch')}, "
        f"seed {small.get('seed_everything')}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
