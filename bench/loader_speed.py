"""Loader throughput of ``maeselect.data.ChunkDataModule``: samples/s at batch 32, 2 views, 96x96.

Writes its own ACT-layout episodes (400 steps, noise-free frames that compress roughly like renders:
flat wall, banded table, two moving boxes), stored one frame a chunk, uncompressed, lzf and gzip
(level 4, as collect), so it needs no simulator. For each storage it measures chunk-pair batches
(``pairs=True``, 4 frames a sample) with ``cache=ram`` and ``cache=none`` for num_workers 0, 1, 2,
plus 480x640 frames resized on the fly (a real rig's recordings). Results go to
``bench/results/loader_speed.json``.

    .venv/bin/python -m bench loader_speed                 # about 3 minutes on 2 cores
    .venv/bin/python -m bench loader_speed --episodes 8 --batches 10   # quick look
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import torch
from tqdm import tqdm

from bench.jsonio import atomic_json
from bench.paths import RESULTS
from maeselect.data import ChunkDataModule

CAMERAS = ["top", "left"]
COMPRESSIONS = {
    "none": {},
    "lzf": {"compression": "lzf"},
    "gzip": {"compression": "gzip", "compression_opts": 4},
}


def render_like_frames(length: int, h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """(length, h, w, 3) uint8 frames with the statistics of noise-free renders: a flat wall, a floor
    of flat colour, a smoothly lit table, two boxes moving along smooth paths. (A 96x96 MuJoCo render
    of box_in_bin compresses about 6.5x with lzf and 11x with gzip; these frames similarly.)"""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    base = np.empty((h, w, 3), np.float32)
    base[:] = (70, 80, 95)  # wall
    base[yy >= h // 3] = (110, 105, 100)  # floor
    table = yy >= h // 2
    lit = np.stack([150 + 40 * yy / h, 130 + 30 * xx / w, 100 + 20 * (xx + yy) / (h + w)], axis=-1)
    base[table] = lit[table]
    base = base.astype(np.uint8)
    frames = np.empty((length, h, w, 3), np.uint8)
    phase = rng.uniform(0, 2 * np.pi, size=2)
    boxes = (((200, 40, 40), max(2, h // 8)), ((40, 60, 200), max(2, h // 6)))
    for t in range(length):
        img = base.copy()
        for k, (colour, size) in enumerate(boxes):
            cy = int(h // 3 + (h * 2 // 3 - size) * (0.5 + 0.45 * np.sin(t / 40 + phase[k])))
            cx = int((w - size) * (0.5 + 0.45 * np.cos(t / (55 + 10 * k) + phase[k])))
            img[cy : cy + size, cx : cx + size] = colour
        frames[t] = img
    return frames


def write_dataset(directory: Path, episodes: int, length: int, h: int, w: int, storage: dict) -> float:
    """Write ``episodes`` files; return the mean file size in MB."""
    directory.mkdir(parents=True)
    rng = np.random.default_rng(0)
    frames = {c: render_like_frames(length, h, w, rng) for c in CAMERAS}
    sizes = []
    for ep in range(episodes):
        path = directory / f"episode_{ep:06d}.hdf5"
        with h5py.File(path, "w") as f:
            f.attrs["sim"] = True
            f.attrs["task"] = "bench"
            f["observations/qpos"] = rng.normal(size=(length, 14)).astype(np.float32)
            f["observations/qvel"] = rng.normal(size=(length, 14)).astype(np.float32)
            f["action"] = rng.normal(size=(length, 14)).astype(np.float32)
            for c in CAMERAS:
                # Roll in time so episodes differ without paying for new frames each time.
                f.create_dataset(f"observations/images/{c}", data=np.roll(frames[c], ep * 7, axis=0),
                                 chunks=(1, h, w, 3), **storage)
        sizes.append(path.stat().st_size)
    return float(np.mean(sizes)) / 1e6


def measure(data_dir: Path, cache: str, workers: int, batches: int, batch_size: int) -> dict:
    t0 = time.perf_counter()
    dm = ChunkDataModule(str(data_dir), CAMERAS, chunk_size=100, image_size=96, batch_size=batch_size,
                         num_workers=workers, val_fraction=0.0, cache=cache, ram_budget_gb=8.0)
    dm.prepare_data()
    dm.setup("fit")
    setup_s = time.perf_counter() - t0
    loader = dm.train_dataloader()
    it = iter(loader)
    for _ in range(2):  # worker start-up and the first file opens are not the steady state
        next(it)
    t0 = time.perf_counter()
    n = 0
    for _ in range(batches):
        try:
            batch = next(it)
        except StopIteration:
            it = iter(loader)
            batch = next(it)
        n += len(batch["t"])
    seconds = time.perf_counter() - t0
    del it, loader
    dm.teardown()
    gc.collect()
    return {"cache": cache, "num_workers": workers, "samples_per_s": round(n / seconds, 1),
            "batches_per_s": round(n / seconds / batch_size, 2), "setup_s": round(setup_s, 2)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--length", type=int, default=400)
    parser.add_argument("--batches", type=int, default=30, help="timed batches per configuration")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--out", default=str(RESULTS / "loader_speed.json"))
    parser.add_argument("--tmp", default=None, help="where to write the datasets (removed afterwards)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp(prefix="loader_speed_", dir=args.tmp))
    rows, sizes = [], {}
    configs = [(s, c, w) for s in COMPRESSIONS for c in ("ram", "none") for w in (0, 1, 2)]
    configs += [("rig_480x640", c, 2) for c in ("ram", "none")]
    load_before = os.getloadavg()
    try:
        bar = tqdm(configs, desc="loader configs", unit="config")
        for storage, cache, workers in bar:
            bar.set_postfix_str(f"{storage} cache={cache} workers={workers}")
            directory = tmp / storage
            if storage not in sizes:
                if storage == "rig_480x640":
                    # A few episodes suffice: the cost measured is the per-frame resize.
                    sizes[storage] = write_dataset(directory, min(args.episodes, 4), args.length, 480, 640,
                                                   COMPRESSIONS["none"])
                else:
                    sizes[storage] = write_dataset(directory, args.episodes, args.length, 96, 96,
                                                   COMPRESSIONS[storage])
            for stale in directory.glob("stats.json"):
                stale.unlink()
            row = {"storage": storage, **measure(directory, cache, workers, args.batches, args.batch_size)}
            rows.append(row)
            tqdm.write(json.dumps(row))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    result = {
        "description": "ChunkDataModule train loader, pairs=True (4 frames a sample), chunk 100, 2 views, "
                       "96x96 uint8, random order; rig_480x640 frames are resized to 96 (square crop)",
        "batch_size": args.batch_size,
        "episodes": args.episodes,
        "episode_len": args.length,
        "timed_batches": args.batches,
        "file_mb_per_episode": {k: round(v, 2) for k, v in sizes.items()},
        "results": rows,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "torch": torch.__version__,
                    "h5py": h5py.__version__, "hdf5": h5py.version.hdf5_version,
                    "loadavg_before": [round(x, 2) for x in load_before],
                    "loadavg_after": [round(x, 2) for x in os.getloadavg()]},
        "command": "python -m bench loader_speed " + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_json(out, result)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
