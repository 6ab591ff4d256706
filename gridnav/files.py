"""Atomic file writes (nothing half-written is ever left at the destination), output path checks,
and the one conversion of values to JSON."""

from __future__ import annotations

import math
import os
import uuid
from pathlib import Path

import numpy as np

from .errors import OutputPathError


def _same(a: Path, b: Path) -> bool:
    try:
        if os.path.samefile(a, b):
            return True
    except OSError:
        pass
    return a.resolve() == b.resolve()


def _inside(p: Path, folder: Path) -> bool:
    try:
        p.resolve().relative_to(folder.resolve())
    except ValueError:
        return False
    return True


def check_out_path(path, suffix: str | tuple[str, ...] = "", flag: str = "out", inputs=()) -> Path:
    """``path`` as a Path, if a command may write a file there; OutputPathError (one line)
    otherwise, checked before any work starts. Refused: a name ending in ``/`` (a folder, not a
    file name); anything that exists but is not a regular file (a folder, a FIFO, a device, a
    socket) or is a symlink; a path under a file; a suffix other than ``suffix`` (one or several,
    compared case-insensitively; "" accepts any); and the same file as one of ``inputs`` or a
    path inside an input folder (a model folder), so an output never replaces an input."""
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if not text:
        raise OutputPathError(f"{flag}: an empty path is not a file name")
    if text.endswith(("/", os.sep)):
        raise OutputPathError(f"{flag}: {text!r} ends in '/', so it names a folder; give a file path")
    p = Path(text)
    suffixes = (suffix,) if isinstance(suffix, str) else tuple(suffix)
    if p.is_symlink():
        raise OutputPathError(f"{flag}: {text!r} is a symlink; give the path of a regular file or a new one")
    if p.is_dir():
        raise OutputPathError(f"{flag}: {text!r} is a folder; give a file path" + (f" ending in {suffixes[0]}" if suffixes[0] else ""))
    if p.exists() and not p.is_file():
        raise OutputPathError(f"{flag}: {text!r} is not a regular file (a FIFO, device or socket); refusing to write it")
    if any(suffixes) and p.suffix.lower() not in {s.lower() for s in suffixes}:
        raise OutputPathError(f"{flag}: {text!r} must end in {' or '.join(suffixes)} (the format written)")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputPathError(f"{flag}: {str(parent)!r} is a file, so {text!r} cannot be created")
            break
    for inp in inputs:
        if inp is None:
            continue
        inp = Path(inp)
        if (inp.is_dir() or not inp.exists()) and _inside(p, inp):
            raise OutputPathError(f"{flag}: {text!r} is inside {str(inp)!r}, an input of this command; refusing to write there")
        if inp.exists() and _same(p, inp):
            raise OutputPathError(f"{flag}: {text!r} is {str(inp)!r}, an input of this command; refusing to overwrite it")
    return p


def check_out_dir(path, flag: str = "out", inputs=(), replaced: bool = False) -> Path:
    """``path`` as a Path, if a command may create or fill a folder there: OutputPathError if it
    exists as anything but a folder (a symlink to a folder may be filled, never replaced), or
    is an input of the command or an input folder (or lies inside one); with ``replaced`` (the
    folder is replaced as a whole, as a model folder is) also when an input lies inside it."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"{flag}: {str(p)!r} exists and is not a folder")
    if p.is_symlink() and (replaced or not p.exists()):  # a link to a folder is fine to fill, not to replace
        raise OutputPathError(f"{flag}: {str(p)!r} is a symlink; give a folder or a new path")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputPathError(f"{flag}: {str(parent)!r} is a file, so {str(p)!r} cannot be created")
            break
    for inp in inputs:
        if inp is None:
            continue
        inp = Path(inp)
        if inp.exists() and (_same(p, inp) or (inp.is_dir() and _inside(p, inp))):
            raise OutputPathError(f"{flag}: {str(p)!r} is or lies inside {str(inp)!r}, an input of this command")
        if replaced and p.exists() and _inside(inp, p):
            raise OutputPathError(f"{flag}: {str(p)!r} holds {str(inp)!r}, an input of this command; "
                                  "replacing the folder would delete it")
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
