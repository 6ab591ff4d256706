"""Atomic file writes (nothing half-written is ever left at the destination), output path checks,
and the one conversion of values to JSON."""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
import shutil
import uuid
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .errors import OutputPathError
from .interrupts import check, deferred

log = logging.getLogger(__name__)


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


def utf8_name(path) -> str | None:
    """Why ``path`` cannot be handed to the file formats' libraries (pyarrow, Rerun, PyAV take
    UTF-8 names): a line saying so, or None when it can."""
    text = os.fsdecode(os.fspath(path))
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return f"{repr(os.fsencode(text))[1:]} is not a UTF-8 name (gridnav's file formats need one)"
    return None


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
    if utf8_name(text):
        raise OutputPathError(f"{flag}: {utf8_name(text)}")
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
    if utf8_name(p):
        raise OutputPathError(f"{flag}: {utf8_name(p)}")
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


_TEMP = re.compile(r"\.(?P<pid>[0-9]+)\.[0-9a-f]{8}\.part")


def _temp_stem(path: Path) -> str:
    """``.{name}``, or for a name too long to take the temporary's tail within the file system's
    255-byte limit, ``.`` and 32 hex digits of the name's sha256."""
    stem = f".{path.name}"
    return stem if len(os.fsencode(stem)) <= 200 else "." + hashlib.sha256(os.fsencode(path.name)).hexdigest()[:32]


def temp_name(path: Path, suffix: str = "") -> Path:
    """The temporary beside ``path`` that this process writes: ``.{name}.{pid}.{8 hex}.part{suffix}``
    (hidden, with the writer's process id, so that a killed writer's leftovers are recognisable;
    a long name is replaced by its hash, so the temporary fits whenever ``path`` does)."""
    return path.parent / f"{_temp_stem(path)}.{os.getpid()}.{uuid.uuid4().hex[:8]}.part{suffix}"


def _writer_alive(pid: int, mtime: float) -> bool:
    """Whether process ``pid`` may still be writing a temporary last modified at ``mtime``: it
    exists, and (where /proc tells) it started before that time (else the id was reused, e.g.
    after a reboot)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        if fields[0] in ("Z", "X"):  # exited, not yet reaped
            return False
        start_ticks = int(fields[19])
        boot = next(float(ln.split()[1]) for ln in Path("/proc/stat").read_text().splitlines() if ln.startswith("btime"))
        started = boot + start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return True
    return started <= mtime + 2.0  # btime and ticks are coarse: allow 2 s


def stale_temporaries(path) -> list[Path]:
    """Temporaries beside ``path`` left by writers that no longer run (SIGKILL, power loss)."""
    path = Path(path)
    prefix = _temp_stem(path)
    out = []
    try:
        names = [e.name for e in os.scandir(path.parent)] if path.parent.is_dir() else []
    except OSError:
        return out
    for name in names:
        m = _TEMP.match(name, len(prefix)) if name.startswith(prefix) else None
        if m is None:
            continue
        f = path.parent / name
        try:
            mtime = f.lstat().st_mtime  # a staging folder's: its creation or last entry
        except OSError:
            continue
        if not _writer_alive(int(m["pid"]), mtime):
            out.append(f)
    return out


def remove_stale_temporaries(path) -> list[Path]:
    """Remove :func:`stale_temporaries` of ``path``, logging a warning for each (once: it is
    gone afterwards); one that cannot be removed is reported and left. Returns those removed."""
    removed = []
    for f in stale_temporaries(path):
        try:
            if f.is_dir() and not f.is_symlink():
                shutil.rmtree(f)
            else:
                f.unlink()
        except OSError as exc:
            log.warning("%s: partial file of a killed run, not removed (%s)", f, exc.strerror or exc)
            continue
        log.warning("removed %s, a partial file left by a killed run", f)
        removed.append(f)
    return removed


class AtomicFile:
    """A temporary file beside ``path`` (see :func:`temp_name`), renamed onto it on success and
    removed on any failure. The temporary name ends in ``suffix`` (for writers that pick a
    container by extension). Entering it first removes the temporaries that killed writers
    left beside ``path`` (:func:`remove_stale_temporaries`); an interrupt received while writing
    (:mod:`gridnav.interrupts`) cancels the rename even if its exception was swallowed."""

    def __init__(self, path, suffix: str = ""):
        self.path = Path(path)
        self.suffix = suffix

    def __enter__(self) -> Path:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise OutputPathError(f"out: {str(self.path.parent)!r} is not a folder (a file is in the way)") from None
        remove_stale_temporaries(self.path)
        self.tmp = temp_name(self.path, self.suffix)
        try:
            self.tmp.touch(exist_ok=False)  # unlike mkstemp, honours the umask
        except OSError as exc:  # read-only, permission denied, disk full: name the target
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        renamed = None
        if isinstance(exc, OSError) and exc.filename in (None, str(self.tmp)):
            try:
                exc.filename = str(self.path)  # report the file asked for, not our temporary
            except AttributeError:  # a subclass with a read-only filename (PyAV's)
                renamed = OSError(exc.errno, exc.strerror, str(self.path))
        try:
            if exc_type is None:
                check()
                os.replace(self.tmp, self.path)
        finally:
            if exc_type is not None or self.tmp.exists():
                self.tmp.unlink(missing_ok=True)
        if renamed is not None:
            raise renamed from exc
        return False


JSON_MAX_BYTES = 2**24
"""The largest JSON metadata file gridnav reads (manifests, policy.json): 16 MiB."""
JSON_MAX_DEPTH = 64
"""The deepest nesting a JSON metadata file may have."""


def read_json(path, error: type[Exception], what: str, owner: str):
    """The parsed contents of the JSON file ``path`` (a ``what`` of a ``owner`` folder), at most
    :data:`JSON_MAX_BYTES` and :data:`JSON_MAX_DEPTH` deep (both checked before parsing);
    ``error`` (one line naming the file) when it is missing, unreadable, not UTF-8, not JSON, too
    large or too deep."""
    path = Path(path)
    try:
        if path.stat().st_size > JSON_MAX_BYTES:
            raise error(f"{owner}: {str(path)!r} is larger than {JSON_MAX_BYTES} bytes; not a gridnav {what}")
        text = path.read_text(encoding="utf-8")
        if _nesting_exceeds(text):
            raise error(f"{owner}: {str(path)!r} is nested deeper than {JSON_MAX_DEPTH}; not a gridnav {what}")
        return json.loads(text)
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        if isinstance(exc, error):  # raised above (gridnav's file errors are ValueErrors)
            raise
        raise error(f"{owner}: {str(path)!r} is not a readable {what} ({type(exc).__name__})") from None


def _nesting_exceeds(text: str) -> bool:
    """Whether brackets outside strings nest deeper than :data:`JSON_MAX_DEPTH` (before parsing,
    so a deep file cannot exhaust the parser's recursion)."""
    depth, in_string, escaped = 0, False, False
    for ch in text:
        if in_string:
            escaped, in_string = (not escaped and ch == "\\"), in_string and (escaped or ch != '"')
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            if depth > JSON_MAX_DEPTH:
                return True
        elif ch in "]}":
            depth -= 1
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


@contextmanager
def atomic_folder(path):
    """A fresh hidden folder beside ``path`` to fill (named as :func:`temp_name`, so the next
    write removes it if this run is killed); on success it replaces ``path`` (a folder, swapped
    in with renames), on any failure or interrupt it is removed and ``path`` is untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)  # staging folders of killed runs
    tmp = temp_name(path)
    tmp.mkdir()
    try:
        yield tmp
        check()
        if path.exists():
            old = temp_name(path, ".old")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextmanager
def file_set(folder):
    """A hidden staging folder inside ``folder`` for files that belong together (a report, its
    tables and figures): on success they all move into ``folder`` at once (renames that an
    interrupt cannot cut in the middle: a :class:`gridnav.interrupts.deferred` section), each
    replacing the file of its name; on any failure or interrupt the staging folder is removed
    and ``folder`` keeps what it had."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputPathError(f"out: {str(folder)!r} is not a folder (a file is in the way)") from None
    remove_stale_temporaries(folder / "files")  # staging folders of killed runs
    tmp = temp_name(folder / "files")
    tmp.mkdir()
    try:
        yield tmp
        check()
        with deferred():
            for f in sorted(tmp.iterdir()):
                os.replace(f, folder / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
