"""Reading and writing the bench's JSON results: a file is whole or absent, never half-written."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def atomic_json(path: str | Path, obj: Any, indent: int = 1) -> Path:
    """Write ``obj`` as JSON to ``path`` through a temporary file in the same folder and a rename,
    so a reader (or a run killed mid-write) never sees a partial file; the folder is created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w") as f:
            f.write(json.dumps(obj, indent=indent))
            f.flush()
            os.fsync(f.fileno())  # the rename must not land before the bytes do
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


_MISSING = object()


def read_json(path: str | Path, default: Any = _MISSING) -> Any:
    """The JSON in ``path``; ``default`` if the file does not exist (without one, a missing file is
    an error). A file that is not JSON is an error naming the file and the place."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        if default is _MISSING:
            raise FileNotFoundError(f"{path}: no such JSON file") from None
        return default
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
