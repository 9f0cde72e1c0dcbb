"""CPU seconds an optimizer step of a running ``lerobot-train``, read from outside the process.

lerobot-train logs wall-clock seconds a step (``updt_s``, ``data_s``), which a shared, busy
machine inflates by whatever else runs. This samples the process's CPU time (``/proc/<pid>/stat``,
all its threads) against the step counter of its progress bar in the log, so the figure can be set
beside our own rows' CPU seconds a step (bench/peers/lerobot/ours_speed.py) however busy the cores.

    python bench/peers/lerobot/cpu_per_step.py --pid PID --log OUT.log --steps 20 [--json FILE --key act]

Stdlib only: runs with either venv. Linux only (``/proc``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import time
from pathlib import Path

PROGRESS = re.compile(rb"\| *(\d+)/(\d+) \[")
WARMUP = 3  # the first steps: allocations, the first decoded frames


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (all threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def last_step(log: Path) -> int | None:
    """The step of the last progress-bar update in lerobot-train's log (None before the first)."""
    with log.open("rb") as f:
        f.seek(max(0, log.stat().st_size - 4096))
        hits = PROGRESS.findall(f.read())
    return int(hits[-1][0]) if hits else None


def watch(pid: int, log: Path, steps: int, poll_s: float = 2.0, timeout_s: float = 7200) -> dict:
    """Follow ``pid`` until ``steps`` more steps past warm-up have run; CPU and wall seconds a step.

    The step counter moves when a step ends, so CPU time is read at the first poll that sees a new
    step: each reading is late by at most one poll, the same at both ends of the span.
    """
    t_end = time.monotonic() + timeout_s
    marks: list[tuple[int, float, float]] = []
    seen, first = None, True
    while time.monotonic() < t_end:
        try:
            cpu = cpu_seconds(pid)
        except (FileNotFoundError, ProcessLookupError):
            break
        step = last_step(log) if log.exists() else None
        if first:
            # the step running when the watch starts began earlier: time from the next boundary on
            seen, first = step, False
        elif step is not None and step != seen:
            seen = step
            if step >= WARMUP:
                marks.append((step, cpu, time.monotonic()))
            if marks and step - marks[0][0] >= steps:
                break
        time.sleep(poll_s)
    if len(marks) < 2 or marks[-1][0] == marks[0][0]:
        return {"error": f"process {pid} ran too few steps to time (marks: {marks})"}
    (s0, c0, w0), (s1, c1, w1) = marks[0], marks[-1]
    n = s1 - s0
    return {
        "steps_timed": n,
        "from_step": s0,
        "cpu_s_per_step": round((c1 - c0) / n, 3),
        "wall_s_per_step": round((w1 - w0) / n, 3),
        "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pid", type=int, required=True, help="the lerobot-train process")
    p.add_argument("--log", required=True, help="its log (stdout and stderr)")
    p.add_argument("--steps", type=int, default=20, help="steps to time after warm-up (default 20)")
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--json", default=None, help="merge the result into this file under 'cpu_per_step'")
    p.add_argument("--key", default=None, help="its name there (default: the pid)")
    a = p.parse_args(argv)
    r = watch(a.pid, Path(a.log), a.steps)
    if "cpu_s_per_step" in r:
        r["samples_per_cpu_s"] = round(a.batch / r["cpu_s_per_step"], 2)
    print(json.dumps(r), flush=True)
    if a.json:
        path = Path(a.json)
        doc = json.loads(path.read_text()) if path.exists() else {}
        doc.setdefault("cpu_per_step", {})[a.key or str(a.pid)] = r
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
        tmp.replace(path)


if __name__ == "__main__":
    main()
