"""Video decode speed: PyAV (maeselect's decoder) against torchcodec, side by side in one run.

    python bench/decode_speed.py [--frames 300] [--sizes 96x96,240x320] [--repeats 3]

Writes a 300-frame smooth test video per codec (av1 as LeRobot writes it, h264, mpeg4) and size with
maeselect's own writer, then decodes every frame to RGB uint8 with
``maeselect.data.video.VideoPool.segment`` (PyAV) and with torchcodec's ``VideoDecoder`` (when it
imports: it needs the system's FFmpeg libraries), each with ffmpeg's default threading and with one
thread. Reports frames/s (median of ``--repeats``) and the ratio, in
bench/results/decode_speed.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from maeselect.data.stats import write_json_atomic  # noqa: E402
from maeselect.data.video import CODECS, VideoPool, VideoWriter  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "decode_speed.json"


def _frames(n: int, h: int, w: int) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    t = np.arange(n)[:, None, None]
    out = np.stack([(xx * 255 // w + 2 * t) % 256, (yy * 255 // h + t) % 256,
                    np.broadcast_to((128 + 60 * np.sin(t / 10.0)).astype(int), (n, h, w))], axis=-1)
    return out.astype(np.uint8)


def _pyav(path: Path, n: int, fps: int, threads: int | None) -> float:
    pool = VideoPool()
    if threads is not None:
        c = pool._container(path)
        c.streams.video[0].thread_count = threads
    t0 = time.perf_counter()
    out = pool.segment(path, 0.0, fps, 0, n)
    dt = time.perf_counter() - t0
    assert out.shape[0] == n
    pool.close()
    return n / dt


def _torchcodec(path: Path, n: int, threads: int | None) -> float:
    from torchcodec.decoders import VideoDecoder

    kw = {"num_ffmpeg_threads": threads} if threads is not None else {}
    t0 = time.perf_counter()
    dec = VideoDecoder(str(path), dimension_order="NHWC", **kw)
    batch = dec.get_frames_in_range(0, n)
    dt = time.perf_counter() - t0
    assert batch.data.shape[0] == n
    return n / dt


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--sizes", default="96x96,240x320")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=str(RESULTS))
    args = p.parse_args(argv)
    try:
        import torchcodec

        tc_version = torchcodec.__version__
    except Exception as e:  # missing, or the system lacks the FFmpeg libraries it links against
        tc_version, tc_error = None, f"{type(e).__name__}: {e}"
    import av
    import torch

    rows = []
    fps = 50
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes.split(","):
            h, w = (int(x) for x in size.split("x"))
            frames = _frames(args.frames, h, w)
            for codec in CODECS:
                path = Path(tmp) / f"{codec}_{h}x{w}.mp4"
                with VideoWriter(path, fps, w, h, codec) as vw:
                    vw.write(frames)
                for threads in (None, 1):
                    row = {"codec": codec, "height": h, "width": w, "frames": args.frames,
                           "threads": "default" if threads is None else threads,
                           "pyav_fps": statistics.median(_pyav(path, args.frames, fps, threads)
                                                         for _ in range(args.repeats))}
                    if tc_version is not None:
                        row["torchcodec_fps"] = statistics.median(_torchcodec(path, args.frames, threads)
                                                                  for _ in range(args.repeats))
                        row["torchcodec_over_pyav"] = row["torchcodec_fps"] / row["pyav_fps"]
                    rows.append(row)
                    print(json.dumps(row))
    result = {"bench": "decode_speed", "pyav": av.__version__, "torchcodec": tc_version,
              "torch": torch.__version__, "machine": platform.processor() or platform.machine(),
              "cpus": os.cpu_count(), "rows": rows}
    if tc_version is None:
        result["torchcodec_error"] = tc_error
    write_json_atomic(args.out, result)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
