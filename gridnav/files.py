"""Atomic file writes (nothing half-written is ever left at the destination), output path checks,
and the one conversion of values to JSON."""

from __future__ import annotations

import math
import os
import uuid
from pathlib import Path

import numpy as np

from .errors import OutputPathError


def check_out_path(path, suffix: str = "", flag: str = "out") -> Path:
    """``path`` as a Path; OutputPathError (one line) if it is an existing folder or lies under a
    file, checked before any work starts."""
    p = Path(path)
    if p.is_dir():
        raise OutputPathError(f"{flag}: {str(p)!r} is a folder; give a file path" + (f" ending in {suffix}" if suffix else ""))
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputPathError(f"{flag}: {str(parent)!r} is a file, so {str(p)!r} cannot be created")
            break
    return p


class AtomicFile:
    """A temporary file beside ``path``, renamed onto it on success and removed on any failure.
    The temporary name ends in ``suffix`` (for writers that pick a container by extension)."""

    def __init__(self, path, suffix: str = ""):
        self.path = Path(path)
        self.suffix = suffix

    def __enter__(self) -> Path:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise OutputPathError(f"out: {str(self.path.parent)!r} is not a folder (a file is in the way)") from None
        self.tmp = self.path.parent / f".{self.path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.part{self.suffix}"
        self.tmp.touch(exist_ok=False)  # unlike mkstemp, honours the umask
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
        return False


def write_text_atomic(path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file renamed into place."""
    path = Path(path)
    with AtomicFile(path) as tmp:
        tmp.write_text(text)
    return path


def jsonable(value):
    """``value`` as plain JSON data: numpy scalars and arrays become Python numbers and lists,
    tuples become lists, dict keys become strings, and NaN or infinite floats become None
    (JSON has no NaN); everything else is returned as it is."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
