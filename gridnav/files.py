"""Atomic file writes (nothing half-written is ever left at the destination), output path checks,
one writer per output (an advisory lock beside it), and the one conversion of values to JSON."""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import math
import os
import re
import shutil
import time
import uuid
from contextlib import contextmanager, suppress
from pathlib import Path

import numpy as np

from .errors import OutputPathError
from .interrupts import check, deferred
from .reading import read_bytes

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


def _overlap(out: Path, inp: Path) -> str | None:
    """How output ``out`` meets input ``inp``: "is", "lies inside", "holds", or None (apart)."""
    if _same(out, inp):
        return "is"
    if _inside(out, inp):
        return "lies inside"
    return "holds" if _inside(inp, out) else None


def _not_the_working_folder(p: Path, flag: str) -> None:
    """OutputPathError if folder ``p`` is the working folder or one of its parents."""
    try:
        cwd = Path.cwd().resolve()
    except OSError:  # the working folder was removed: nothing to protect
        return
    r = p.resolve()
    if r == cwd or r in cwd.parents:
        what = "the working folder" if r == cwd else f"a parent of the working folder ({str(cwd)!r})"
        raise OutputPathError(f"{flag}: {str(p)!r} is {what}; give a folder of its own")


def check_out_dir(path, flag: str = "out", inputs=(), replaced: bool = False) -> Path:
    """``path`` as a Path, if a command may create or fill a folder there: OutputPathError if it
    exists as anything but a folder, is a dangling symlink, is the working folder or a parent of
    it, or is, lies inside or holds one of ``inputs`` (the command's input files and folders);
    with ``replaced`` (the folder is replaced as a whole, as a model folder is) also when it is a
    symlink (a link to a folder is fine to fill, not to replace)."""
    p = Path(path)
    if utf8_name(p):
        raise OutputPathError(f"{flag}: {utf8_name(p)}")
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"{flag}: {str(p)!r} exists and is not a folder")
    if p.is_symlink() and (replaced or not p.exists()):
        raise OutputPathError(f"{flag}: {str(p)!r} is a symlink" + (" (the folder is replaced whole)" if replaced else "")
                              + "; give a folder or a new path")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputPathError(f"{flag}: {str(parent)!r} is a file, so {str(p)!r} cannot be created")
            break
    _not_the_working_folder(p, flag)
    for inp in inputs:
        how = None if inp is None else _overlap(p, Path(inp))
        if how is not None:
            why = "replacing the folder would delete it" if how == "holds" and replaced else "give a folder apart from them"
            raise OutputPathError(f"{flag}: {str(p)!r} {how} {str(inp)!r}, an input of this command; {why}")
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
    """The parsed contents of the JSON file ``path`` (a ``what`` of a ``owner`` folder): a
    regular file (:mod:`gridnav.reading`: no FIFO or device is opened), at most
    :data:`JSON_MAX_BYTES` counted as it is read and :data:`JSON_MAX_DEPTH` deep (both checked
    before parsing); ``error`` (one line naming the file) when it is missing, not a regular
    file, unreadable, not UTF-8, not JSON, too large or too deep."""
    path = Path(path)
    if not os.path.exists(path):
        raise error(f"{owner}: {str(path)!r} is not a readable {what} (FileNotFoundError)")
    raw = read_bytes(path, owner, error, JSON_MAX_BYTES)  # a regular file only, its bytes capped as read
    try:
        text = raw.decode("utf-8")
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


def lock_path(path) -> Path:
    """The lock file of output ``path``: ``.{name}.lock`` beside the path it resolves to (a link
    and its target share one; a long name is hashed as in :func:`temp_name`)."""
    p = Path(path).resolve()
    return p.parent / f"{_temp_stem(p)}.lock"


def is_lock_name(name: str) -> bool:
    """Whether ``name`` is an output's lock file (:func:`lock_path`), which no folder check
    counts as content: one left by a killed writer is harmless."""
    return len(name) > 6 and name.startswith(".") and name.endswith(".lock")


def _make_folders(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; those this call created, outermost first."""
    missing = [f for f in (folder, *folder.parents) if not f.exists()]
    made = []
    for f in reversed(missing):
        with suppress(FileExistsError):  # another run made it meanwhile
            f.mkdir()
            made.append(f)
    return made


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


class _Lock:
    """The advisory lock of one output: ``flock`` on its lock file (dropped by the kernel when
    the process dies), the holder's pid and start time written in it for a refusal's line."""

    def __init__(self, path, flag: str):
        self.path, self.flag, self.file, self.fd, self.made = Path(path), flag, lock_path(path), None, []

    def acquire(self) -> "_Lock":
        try:
            while self.fd is None:
                self.made += _make_folders(self.file.parent)
                try:
                    fd = os.open(self.file, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
                except FileNotFoundError:
                    if self.file.parent.is_dir():
                        raise
                    continue  # its folder was removed meanwhile (by a refused run that made it): make it again
                self.fd = self._lock(fd)
        except OSError as exc:  # read-only, permission denied, held: name the output, not the lock
            self.release()
            for f in reversed(self.made):  # the folders made for the lock file, unless another run came
                with suppress(OSError):
                    f.rmdir()
            raise exc if isinstance(exc, OutputPathError) else OSError(exc.errno, exc.strerror, str(self.path)) from None
        return self

    def _lock(self, fd: int) -> int | None:
        """``fd``, locked and still the file at :attr:`file` (None: its last holder removed it
        meanwhile, to try again); OutputPathError when another process holds it."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid, _, start = os.pread(fd, 64, 0).decode("ascii", "replace").partition(" ")
            os.close(fd)
            since = f", since {time.strftime('%H:%M:%S', time.localtime(int(start)))}" if start.strip().isdigit() else ""
            raise OutputPathError(f"{self.flag}: {str(self.path)!r} is being written by another gridnav run (pid "
                                  f"{pid if pid.isdigit() else 'not yet written'}{since}); wait for it to end or "
                                  "give another path") from None
        except OSError as exc:  # a file system without flock: go on unlocked, and say so
            log.warning("%s: cannot be locked against a second writer (%s)", self.path, exc.strerror or exc)
        if not _same_file(fd, self.file):
            os.close(fd)
            return None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {int(time.time())}\n".encode(), 0)
        return fd

    def release(self) -> None:
        with deferred():  # an interrupt cannot leave the file behind
            fd, self.fd = self.fd, None
            if fd is not None:
                with suppress(OSError):
                    if _same_file(fd, self.file):
                        self.file.unlink()
                os.close(fd)


@contextmanager
def output_lock(paths, flag: str = "out"):
    """Hold the lock of every output in ``paths`` (None skipped) for the block, one writer per
    output: a path another process holds is an OutputPathError naming it and that process's
    pid, at once (the parent folders made for its lock file removed again). Released, the lock
    files removed, however the block ends; a killed writer's lock file is taken over (its flock
    died with it). Yields the lock files."""
    locks: list[_Lock] = []
    try:
        for p in paths:
            if p is not None:
                locks.append(_Lock(p, flag).acquire())
        yield [lock.file for lock in locks]
    finally:
        for lock in reversed(locks):
            lock.release()
