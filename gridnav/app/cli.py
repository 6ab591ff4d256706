"""The ``gridnav`` command: parses arguments, calls the library, prints.

Every subcommand has a ``parser_<name>`` function that declares its flags and a ``cmd_<name>``
handler, in the module of its concept (:mod:`.data`, :mod:`.learning`, :mod:`.rollouts`,
:mod:`.studies`, :mod:`.demo`, :mod:`.rl`). Library errors (GridnavError) and bad flags become one line on
stderr and exit status 2; heavy modules (torch, pymunk, rerun, cv2) are imported inside the
command that needs them.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys

from .. import interrupts
from ..errors import ConfigError, GridnavError
from . import data, demo, learning, rl, rollouts, studies
from .args import Parser, Progress, UsageError, dataset_config_from_args, load_policy  # noqa: F401 (public)
from .reports import describe_dataset, deviation_table, metrics_table  # noqa: F401 (public)

COMMANDS = {
    "generate": data, "world": data, "info": data, "evaluate": rollouts, "dagger": learning, "demo": demo,
    "record": rollouts, "video": rollouts, "fidelity": studies, "train": learning, "score": learning,
    "reproduce": studies, "eda": studies, "rl": rl,
}
"""Subcommand -> the module holding its ``parser_<name>`` and ``cmd_<name>`` (help order)."""


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="gridnav", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for name, module in COMMANDS.items():
        getattr(module, f"parser_{name}")(sub)
    return parser


class _OneLine(logging.Handler):
    """The library's warnings (e.g. a killed run's partial file removed) as one stderr line each."""

    def emit(self, record):
        print(f"gridnav: warning: {record.getMessage()}", file=sys.stderr)


def _exit_now(signum=None, frame=None):
    """Exit with status 130 at once, skipping the interpreter's teardown (seconds on a loaded
    machine, with numba, pandas and pyarrow loaded): used once files are committed or removed."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # a flush interrupted by this very signal, or a closed pipe
            pass
    os._exit(130)


def _os_error(exc: OSError) -> str:
    """One line for a failed system call: what failed (disk full, read-only, ...) and on what."""
    what = exc.strerror
    if not what:  # e.g. pyarrow's "Error writing bytes to file. Detail: [errno 27] File too large"
        import re

        code = exc.errno or next((int(m) for m in re.findall(r"errno (\d+)", str(exc))), None)
        what = os.strerror(code) if code else (str(exc).splitlines() or [type(exc).__name__])[0]
    name = exc.filename if exc.filename is not None else ""
    return f"{what}: {name}".rstrip(": ")


def _run(argv) -> int:
    try:
        args = build_parser().parse_args(argv)
        rc = getattr(COMMANDS[args.command], f"cmd_{args.command}")(args)
        interrupts.check()  # an interrupt whose exception something swallowed
        return rc
    except (GridnavError, ConfigError) as exc:
        print(f"gridnav: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("gridnav: error: out of memory (ask for less: see Limits in the README)", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. permission denied, read-only, disk full: one line, not a traceback
        print(f"gridnav: error: {_os_error(exc)}", file=sys.stderr)
        return 2


def main(argv=None) -> int:
    """Run the command line ``argv`` (default: sys.argv). SIGINT and SIGTERM stop it with
    status 130, leaving no partial output (see :mod:`gridnav.interrupts`); run as a program
    (``argv`` None), an interrupt after the command ends exits 130 at once."""
    previous = interrupts.install()
    handler = _OneLine(logging.WARNING)
    logger = logging.getLogger("gridnav")
    logger.addHandler(handler)
    try:
        try:
            return _run(argv)
        except KeyboardInterrupt:  # also one raised while another error was being reported
            print("gridnav: interrupted", file=sys.stderr)
            if argv is None:  # a program: partial files are gone (the `with` blocks unwound)
                _exit_now()
            return 130
    finally:
        held = signal.pthread_sigmask(signal.SIG_BLOCK, interrupts.SIGNALS)
        logger.removeHandler(handler)
        if argv is None:
            for s in interrupts.SIGNALS:
                signal.signal(s, _exit_now)
        else:
            interrupts.restore(previous)
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


if __name__ == "__main__":
    sys.exit(main())
