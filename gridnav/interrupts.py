"""Interrupt requests (SIGINT, SIGTERM) that cannot be lost.

Python turns a signal into an exception at whatever bytecode the main thread runs next; when
that happens inside a ``__del__``, a weakref callback or a library's broad ``except``, the
``KeyboardInterrupt`` is swallowed ("Exception ignored in ...") and the program carries on. The
handler installed here records the request before raising, and :func:`check` raises again at
the places that must not go on after an interrupt (before an output file is committed, between
chunks of work), so an interrupt is honoured even when its first exception was lost; the
"Exception ignored" report of such a swallowed interrupt is not printed (it is not an error:
the interrupt is honoured next).
Library code only reads the flag; the command line installs the handler, and sets
:data:`on_late` once its command is over, so that a later interrupt ends the program at once
instead of raising where nothing catches it.
"""

from __future__ import annotations

import signal
import sys

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_requested = [0]  # the signal number of the pending request, 0 for none
_deferring = [0]  # depth of nested `deferred` sections
on_late = None
"""When set (a callable without arguments), an interrupt calls it instead of raising: the
program sets it, by a plain assignment that no signal can cut in half, once its command has
returned (the program's exit path then stops at once with status 130, see ``gridnav.app.cli``)."""


def _handler(signum, frame):
    _requested[0] = signum
    if on_late is not None:
        on_late()
    if not _deferring[0]:
        raise KeyboardInterrupt


def _unraisable(report) -> None:
    """``sys.unraisablehook`` while installed: drops the report of an interrupt that Python
    swallowed (recorded, so :func:`check` raises it again), passes every other one on."""
    if isinstance(report.exc_value, KeyboardInterrupt) and _requested[0]:
        return
    _hook[0](report)


_hook = [sys.unraisablehook]  # the hook that _unraisable passes reports on to


class deferred:
    """A section that an interrupt must not cut in the middle (starting or reaping worker
    processes, which would otherwise be left running or unreaped): an interrupt received
    inside is recorded and raised when the section ends. Keep such sections short."""

    def __enter__(self):
        _deferring[0] += 1

    def __exit__(self, *exc):
        _deferring[0] -= 1
        check()
        return False


def install() -> dict:
    """Handle SIGINT and SIGTERM by recording the request and raising KeyboardInterrupt, and
    silence the reports of swallowed ones; clears any earlier request and :data:`on_late`.
    Returns the previous handlers and unraisable hook (for :func:`restore`)."""
    global on_late
    _requested[0] = 0
    on_late = None
    previous = {s: signal.signal(s, _handler) for s in SIGNALS}
    previous["unraisablehook"] = sys.unraisablehook
    if sys.unraisablehook is not _unraisable:
        _hook[0] = sys.unraisablehook
    sys.unraisablehook = _unraisable
    return previous


def restore(previous: dict) -> None:
    """Put back the handlers :func:`install` returned, and forget the request (the caller's
    code, which runs next, must not see an interrupt that was already honoured)."""
    global on_late
    _requested[0] = 0
    on_late = None
    for s, h in previous.items():
        if s == "unraisablehook":
            sys.unraisablehook = h
        else:
            signal.signal(s, h if h is not None else signal.SIG_DFL)


def requested() -> int:
    """The signal number of an interrupt received since :func:`install` (0: none)."""
    return _requested[0]


def check() -> None:
    """Raise KeyboardInterrupt if an interrupt was received (even one whose exception was lost)."""
    if _requested[0]:
        raise KeyboardInterrupt
