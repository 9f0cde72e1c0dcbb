"""mp4 video in and out with PyAV (its wheel bundles ffmpeg with dav1d, SVT-AV1, x264 and mpeg4).

LeRobot v3.0 stores each camera as mp4 files that concatenate many episodes; an episode is the
segment ``[from_timestamp, to_timestamp)`` of one file. :class:`VideoPool` decodes such a segment
(seeking to the key frame before it), with one open container per file and process. Frame ``i`` of
a segment is the decoded frame whose presentation time is nearest ``from_timestamp + i / fps``.

Why PyAV rather than torchcodec: a one-off measurement of both (docs/history/one-off-experiments.md); see
docs/lerobot.md for the figures. torchcodec needs the system's ffmpeg libraries, PyAV brings its own.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import numpy as np

CODECS = {"av1": "libsvtav1", "h264": "libx264", "mpeg4": "mpeg4"}
"""Codec names of the export -> the PyAV (ffmpeg) encoder. ``av1`` is LeRobot 0.4's default."""


class VideoError(ValueError):
    """A video file is unreadable or shorter than asked; ``path`` names it."""

    def __init__(self, path: str | Path, problem: str):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def probe(path: str | Path) -> dict:
    """``codec``, ``width``, ``height``, ``fps`` and ``duration_s`` of the first video stream of ``path``.

    Raises:
        VideoError: the file does not open as a video (missing, truncated, not an mp4).
    """
    import av

    path = Path(path)
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise VideoError(path, "holds no video stream")
            s = container.streams.video[0]
            duration = None
            if s.duration is not None:
                duration = float(s.duration * s.time_base)
            elif container.duration is not None:
                duration = container.duration / 1e6
            rate = s.average_rate or s.guessed_rate
            return {
                "codec": s.codec_context.name,
                "width": s.codec_context.width,
                "height": s.codec_context.height,
                "fps": float(rate) if rate else None,
                "duration_s": duration,
            }
    except VideoError:
        raise
    except FileNotFoundError as e:
        raise VideoError(path, "does not exist") from e
    except Exception as e:  # av.error.* (InvalidDataError for a truncated mp4 without its index)
        raise VideoError(path, f"cannot be opened as a video (truncated or corrupt?): {e}") from e


class VideoPool:
    """Open video containers, one per file, created lazily by the process that decodes.

    A pool copied into a forked worker (or pickled into a spawned one) starts empty: an ffmpeg
    context must not be shared across processes.
    """

    def __init__(self) -> None:
        self._pid = os.getpid()
        self._open: dict[Path, object] = {}

    def _container(self, path: Path):
        import av

        if self._pid != os.getpid():
            self._open, self._pid = {}, os.getpid()
        c = self._open.get(path)
        if c is None:
            try:
                c = av.open(str(path))
            except FileNotFoundError as e:
                raise VideoError(path, "does not exist") from e
            except Exception as e:
                raise VideoError(path, f"cannot be opened as a video (truncated or corrupt?): {e}") from e
            if not c.streams.video:
                c.close()
                raise VideoError(path, "holds no video stream")
            self._open[path] = c
        return c

    def segment(self, path: str | Path, from_s: float, fps: float, start: int, stop: int) -> np.ndarray:
        """Frames ``start:stop`` of the segment beginning at ``from_s`` seconds: (N, H, W, 3) uint8.

        Raises:
            VideoError: the file is unreadable, or ends (or breaks off) before frame ``stop - 1``.
        """
        path = Path(path)
        count = stop - start
        container = self._container(path)
        stream = container.streams.video[0]
        first_s = from_s + start / fps
        out: np.ndarray | None = None
        filled = np.zeros(count, dtype=bool)
        try:
            # Seek to the key frame at or before the first wanted frame (half a frame early, so a
            # timestamp rounded down in the file still counts), then decode forward.
            target = max(0.0, first_s - 0.5 / fps)
            container.seek(int(target / stream.time_base), stream=stream, backward=True, any_frame=False)
            for frame in container.decode(stream):
                if frame.pts is None:
                    continue
                i = round((float(frame.pts * stream.time_base) - first_s) * fps)
                if i < 0:
                    continue
                if i >= count:
                    break
                rgb = frame.to_ndarray(format="rgb24")
                if out is None:
                    out = np.empty((count, *rgb.shape), dtype=np.uint8)
                out[i] = rgb
                filled[i] = True
        except VideoError:
            raise
        except Exception as e:
            self.drop(path)
            raise VideoError(
                path,
                f"decoding failed near {first_s:.3f} s ({type(e).__name__}: {e}); the file may be truncated",
            ) from e
        if out is None or not filled.all():
            got = int(filled.sum())
            missing = np.flatnonzero(~filled)[:3].tolist()
            raise VideoError(
                path,
                f"has {got} of the {count} frames wanted from {first_s:.3f} s at {fps:g} fps (first missing: "
                f"{[start + m for m in missing]}); the file is truncated or its timestamps disagree with the "
                "episode lengths in meta/episodes",
            )
        return out

    def drop(self, path: Path) -> None:
        c = self._open.pop(Path(path), None)
        if c is not None and self._pid == os.getpid():
            c.close()

    def close(self) -> None:
        if self._pid == os.getpid():
            for c in self._open.values():
                c.close()
        self._open = {}

    def __getstate__(self) -> dict:
        return {}

    def __setstate__(self, state: dict) -> None:
        self.__init__()


class VideoWriter:
    """Append (H, W, 3) uint8 frames to an mp4 at a fixed frame rate; timestamps are ``n / fps``.

    ``codec`` is a key of :data:`CODECS`. AV1 is written as LeRobot writes it (yuv420p, a key
    frame every 2 frames so random access stays cheap, CRF 30); h264 and mpeg4 at high quality.
    """

    def __init__(self, path: str | Path, fps: int, width: int, height: int, codec: str = "av1"):
        import av

        if codec not in CODECS:
            raise ValueError(f"video codec {codec!r} is not one of {list(CODECS)}")
        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole configuration otherwise
        self.path = Path(path)
        self.container = av.open(str(self.path), mode="w")
        options = {
            "av1": {"crf": "30", "preset": "8"},
            "h264": {"crf": "18", "preset": "veryfast"},
            "mpeg4": {"qscale": "2"},
        }[codec]
        self.stream = self.container.add_stream(CODECS[codec], rate=Fraction(fps), options=options)
        self.stream.width, self.stream.height = width, height
        self.stream.pix_fmt = "yuv420p"
        self.stream.codec_context.gop_size = 2
        if codec == "mpeg4":
            self.stream.codec_context.qscale = 2
        self.stream.codec_context.time_base = Fraction(1, fps)
        self.frames = 0

    def write(self, frames: np.ndarray) -> None:
        """``frames``: (N, H, W, 3) uint8."""
        import av

        for rgb in frames:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
            frame.pts = self.frames
            frame.time_base = self.stream.codec_context.time_base
            for packet in self.stream.encode(frame):
                self.container.mux(packet)
            self.frames += 1

    def close(self) -> None:
        for packet in self.stream.encode(None):
            self.container.mux(packet)
        self.container.close()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
