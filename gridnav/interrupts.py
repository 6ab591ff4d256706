"""Interrupt requests (SIGINT, SIGTERM) that cannot be lost.

Python turns a signal into an exception at whatever bytecode the main thread runs next; when
that happens inside a ``__del__``, a weakref callback or a library's broad ``except``, the
``KeyboardInterrupt`` is swallowed ("Exception ignored in ...") and the program carries on. The
handler installed here records the request before raising, and :func:`check` raises again at
the places that must not go on after an interrupt (before an output file is committed, between
chunks of work), so an interrupt is honoured even when its first exception was lost.
Library code only reads the flag; the command line installs the handler.
"""

from __future__ import annotations

import signal

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_requested = [0]  # the signal number of the pending request, 0 for none


def _handler(signum, frame):
    _requested[0] = signum
    raise KeyboardInterrupt


def install() -> dict:
    """Handle SIGINT and SIGTERM by recording the request and raising KeyboardInterrupt;
    clears any earlier request. Returns the previous handlers (for :func:`restore`)."""
    _requested[0] = 0
    return {s: signal.signal(s, _handler) for s in SIGNALS}


def restore(previous: dict) -> None:
    """Put back the handlers :func:`install` returned."""
    for s, h in previous.items():
        signal.signal(s, h if h is not None else signal.SIG_DFL)


def requested() -> int:
    """The signal number of an interrupt received since :func:`install` (0: none)."""
    return _requested[0]


def check() -> None:
    """Raise KeyboardInterrupt if an interrupt was received (even one whose exception was lost)."""
    if _requested[0]:
        raise KeyboardInterrupt
