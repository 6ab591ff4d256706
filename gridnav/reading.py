"""The one bounded reader of input files: every format gridnav reads (MovingAI maps and
scenarios, ROS map YAML files and their images, PNG and PGM images, ASCII maps, JSON manifests,
CSV datasets) comes through here.

- Only a regular file is read. A folder, a FIFO, a device or a socket is refused before a byte
  is read: the path is checked with ``os.stat``, then opened with ``O_NONBLOCK`` (so opening a
  FIFO cannot block) and checked again with ``os.fstat`` on the open descriptor.
- At most ``max_bytes`` + 1 bytes are read, in chunks, and more than ``max_bytes`` is refused;
  the size is never taken from ``st_size`` (0 for ``/dev/zero``, stale for a growing file).
- Line caps (``max_lines``, ``max_line_bytes``, and for CSV the fields of a line) are checked
  on each chunk as it is read, so a file that breaks one is refused at the chunk that does.

Every refusal is the caller's exception type with one line, ``{what}: '{path}' {why}``.
"""

from __future__ import annotations

import io
import os
import stat
from contextlib import contextmanager
from pathlib import Path

import numpy as np

CHUNK = 1 << 20
"""Bytes read at a time."""

_KINDS = ((stat.S_ISDIR, "is a folder, not a file"),
          (stat.S_ISFIFO, "is a FIFO (a named pipe), not a regular file"),
          (stat.S_ISCHR, "is a character device, not a regular file"),
          (stat.S_ISBLK, "is a block device, not a regular file"),
          (stat.S_ISSOCK, "is a socket, not a regular file"))


def _fail(error: type[Exception], what: str, path, why: str) -> Exception:
    return error(f"{what}: {str(path)!r} {why}")


def _not_regular(mode: int) -> str | None:
    """Why a file of ``st_mode`` ``mode`` is not read, or None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    return next((why for test, why in _KINDS if test(mode)), "is not a regular file")


def regular_problem(path) -> str | None:
    """Why ``path`` is not read (missing, a folder, a FIFO, a device, a socket, not reachable:
    its ``OSError`` named), or None when it names a regular file (a symlink to one too)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return "is not a file (no such file)"
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the name
        return f"cannot be read ({type(exc).__name__})"
    return _not_regular(st.st_mode)


def check_regular(path, what: str, error: type[Exception]) -> Path:
    """``path`` as a Path if it names a regular file, else ``error`` saying why
    (:func:`regular_problem`)."""
    p = Path(path)
    why = regular_problem(p)
    if why:
        raise _fail(error, what, p, why)
    return p


@contextmanager
def open_regular(path, what: str, error: type[Exception]):
    """The regular file ``path`` open for reading (an unbuffered binary file), refused as
    :func:`check_regular` refuses it, without blocking on a FIFO put there after the check."""
    p = check_regular(path, what, error)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise _fail(error, what, p, f"cannot be read ({type(exc).__name__})") from None
    try:
        why = _not_regular(os.fstat(fd).st_mode)
        if why:
            raise _fail(error, what, p, why)
        os.set_blocking(fd, True)
        fh = os.fdopen(fd, "rb", buffering=0)
    except BaseException:
        os.close(fd)
        raise
    with fh:
        yield fh


class LineCaps:
    """Checks the lines of a file chunk by chunk as it is read: at most ``max_lines`` lines, none
    longer than ``max_line_bytes`` bytes (its line end not counted), and with ``sep`` (one byte)
    at most ``max_fields`` fields on line 1 and no more on any later line than line 1 has (a
    CSV's header bounds its rows). The first line that breaks a cap (lines numbered from 1) is
    raised as ``fail(why)``, ``why`` naming it."""

    def __init__(self, fail, max_lines: int | None = None, max_line_bytes: int | None = None,
                 sep: bytes | None = None, max_fields: int | None = None):
        self.fail, self.max_lines, self.max_line_bytes = fail, max_lines, max_line_bytes
        self.sep = None if sep is None else np.frombuffer(sep, np.uint8)[0]
        self.max_fields = max_fields
        self.ended = 0  # lines ended by a newline so far
        self.partial = 0  # bytes of the line being read
        self.seps = 0  # separators on the line being read
        self.header: int | None = None  # fields of line 1, once it has ended

    def feed(self, chunk: bytes) -> None:
        a = np.frombuffer(chunk, np.uint8)
        ends = np.flatnonzero(a == 10)
        tail = len(a) - int(ends[-1]) - 1 if len(ends) else self.partial + len(a)  # bytes of the unended line
        if self.max_lines is not None and self.ended + len(ends) + (tail > 0) > self.max_lines:
            raise self.fail(f"has more than {self.max_lines} lines")
        found = [f for f in (self._long_line(ends, tail), self._wide_line(a, ends)) if f is not None]
        if found:
            raise self.fail(min(found)[1])
        self.partial = tail
        self.ended += len(ends)

    def _long_line(self, ends: np.ndarray, tail: int) -> tuple[int, str] | None:
        """(number, why) of the chunk's first line longer than the cap, or None."""
        if self.max_line_bytes is None:
            return None
        lengths = np.append(np.diff(ends, prepend=-1) - 1, tail)  # the lines ending here, then the unended one
        lengths[0] += self.partial if len(ends) else 0
        over = np.flatnonzero(lengths > self.max_line_bytes)
        if not len(over):
            return None
        line = self.ended + 1 + int(over[0])
        return line, f"line {line} is longer than {self.max_line_bytes} bytes"

    def _wide_line(self, a: np.ndarray, ends: np.ndarray) -> tuple[int, str] | None:
        """(number, why) of the chunk's first line with more fields than its cap, or None; the
        header's field count is taken from line 1 once it ends."""
        if self.sep is None:
            return None
        seps = np.flatnonzero(a == self.sep)
        counts = np.append(np.diff(np.searchsorted(seps, ends), prepend=0), 0)  # separators per line
        counts[-1] = len(seps) - counts[:-1].sum()  # the unended line's
        counts[0] += self.seps
        self.seps = int(counts[-1])
        first = self.ended + 1
        caps = np.full(len(counts), self.max_fields if self.max_fields is not None else np.iinfo(np.int64).max)
        if self.header is None and len(ends):
            self.header, header_cap = int(counts[0]) + 1, caps[0]
            caps = np.minimum(caps, self.header)
            caps[0] = header_cap
        elif self.header is not None:
            caps = np.minimum(caps, self.header)
        over = np.flatnonzero(counts + 1 > caps)
        if not len(over):
            return None
        line, cap = first + int(over[0]), int(caps[over[0]])
        whose = f" (the header has {self.header})" if line > 1 and self.header is not None else ""
        return line, f"line {line} has more than {cap} fields{whose}"


class BoundedFile(io.RawIOBase):
    """A readable binary stream over an open regular file that refuses, as the bytes go by,
    more than ``max_bytes`` bytes or a line that breaks ``caps`` (:class:`LineCaps`): a parser
    reading from it (pandas' CSV reader) never sees the chunk that breaks a cap."""

    def __init__(self, fh, fail, max_bytes: int, caps: LineCaps | None = None):
        super().__init__()
        self._fh, self._fail, self.max_bytes, self._caps = fh, fail, max_bytes, caps
        self.read_bytes = 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        want = min(len(buffer), CHUNK, self.max_bytes + 1 - self.read_bytes)
        data = self._fh.read(max(want, 1))
        self.read_bytes += len(data)
        if self.read_bytes > self.max_bytes:
            raise self._fail(f"is larger than {self.max_bytes} bytes")
        if self._caps is not None and data:
            self._caps.feed(data)
        buffer[:len(data)] = data
        return len(data)


@contextmanager
def bounded_stream(path, what: str, error: type[Exception], max_bytes: int, caps_args: dict | None = None):
    """:class:`BoundedFile` over the regular file ``path`` (refused as :func:`check_regular`
    refuses it); ``caps_args``: the keyword arguments of :class:`LineCaps`, if any."""
    def fail(why: str) -> Exception:
        return _fail(error, what, path, why)

    with open_regular(path, what, error) as fh:
        yield BoundedFile(fh, fail, max_bytes, None if caps_args is None else LineCaps(fail, **caps_args))


def read_bytes(path, what: str, error: type[Exception], max_bytes: int, max_lines: int | None = None,
               max_line_bytes: int | None = None) -> bytes:
    """The bytes of the regular file ``path``: at most ``max_bytes`` of them, at most
    ``max_lines`` lines, none longer than ``max_line_bytes`` (None: no line cap); ``error``
    with one line ``{what}: '{path}' ...`` otherwise."""
    caps = None if max_lines is None and max_line_bytes is None else \
        {"max_lines": max_lines, "max_line_bytes": max_line_bytes}
    out = bytearray()
    with bounded_stream(path, what, error, max_bytes, caps) as stream:
        try:
            while chunk := stream.read(CHUNK):
                out += chunk
        except OSError as exc:
            if isinstance(exc, error):
                raise
            raise _fail(error, what, path, f"cannot be read ({type(exc).__name__})") from None
    return bytes(out)


def read_text(path, what: str, error: type[Exception], max_bytes: int, max_lines: int | None = None,
              max_line_bytes: int | None = None) -> str:
    """:func:`read_bytes` decoded as UTF-8 (a leading byte order mark dropped); ``error`` naming
    the first byte that is not UTF-8."""
    raw = read_bytes(path, what, error, max_bytes, max_lines, max_line_bytes)
    bom = 3 if raw.startswith(b"\xef\xbb\xbf") else 0
    try:
        return raw[bom:].decode("utf-8")
    except UnicodeDecodeError as exc:
        at = bom + exc.start
        raise _fail(error, what, path, f"is not UTF-8 text (byte {at} is {raw[at]:#04x})") from None
