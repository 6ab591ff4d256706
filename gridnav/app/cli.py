"""The ``gridnav`` command: parses arguments, calls the library, prints.

Every subcommand has a ``parser_<name>`` function that declares its flags and a ``cmd_<name>``
handler, in the module of its concept (:mod:`.data`, :mod:`.learning`, :mod:`.rollouts`,
:mod:`.studies`, :mod:`.demo`, :mod:`.rl`). Library errors (GridnavError) and bad flags become one line on
stderr and exit status 2; each output a command writes is locked from its check until the
command ends (one writer per output, :func:`.args.outputs_held`); heavy modules (torch, pymunk,
rerun, cv2) are imported inside the command that needs them.
"""

from __future__ import annotations

import argparse
import atexit
import logging
import os
import signal
import sys
from typing import NoReturn

from .. import interrupts
from ..errors import ConfigError, GridnavError
from . import data, demo, learning, minari_cmd, rl, rollouts, studies
from .args import (  # noqa: F401 (public)
    Parser, Progress, UsageError, dataset_config_from_args, load_policy, outputs_held,
)
from .reports import describe_dataset, deviation_table, metrics_table  # noqa: F401 (public)

COMMANDS = {
    "generate": data, "world": data, "info": data, "evaluate": rollouts, "dagger": learning, "demo": demo,
    "record": rollouts, "video": rollouts, "fidelity": studies, "train": learning, "score": learning,
    "reproduce": studies, "eda": studies, "rl": rl, "minari": minari_cmd,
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


def _flush() -> bool:
    """Flush stdout and stderr; False if one could not be written (a closed pipe)."""
    ok = True
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # a closed pipe, or a flush cut by an interrupt
            ok = False
    return ok


def _exit_now(signum=None, frame=None):
    """Exit with status 130 at once, skipping the interpreter's teardown (seconds on a loaded
    machine, with numba, pandas and pyarrow loaded): used once files are committed or removed."""
    _flush()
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
        with outputs_held():  # the outputs its checks lock, released once it has ended
            rc = getattr(COMMANDS[args.command], f"cmd_{args.command}")(args)
        interrupts.check()  # an interrupt whose exception something swallowed
        return rc
    except (GridnavError, ConfigError) as exc:
        print(f"gridnav: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("gridnav: error: out of memory (ask for less: see docs/reliability.md)", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. permission denied, read-only, disk full: one line, not a traceback
        print(f"gridnav: error: {_os_error(exc)}", file=sys.stderr)
        return 2


def _command(argv) -> int:
    """Run the command line ``argv`` with the library's warnings on stderr: its exit status,
    130 when an interrupt stopped it (its ``with`` blocks have removed any partial output)."""
    handler = _OneLine(logging.WARNING)
    logger = logging.getLogger("gridnav")
    logger.addHandler(handler)
    try:
        try:
            return _run(argv)
        except KeyboardInterrupt:  # also one raised while another error was being reported
            print("gridnav: interrupted", file=sys.stderr)
            return 130
        except Exception:  # one an interrupt turned into another error: CPython raises TypeError
            if not interrupts.requested():  # ("expected a message argument") when the interrupt
                raise  # lands while it formats an ImportError that an `except ImportError` awaits
            print("gridnav: interrupted", file=sys.stderr)
            return 130
    finally:
        logger.removeHandler(handler)


def _exit_status(code) -> int:
    """The status ``sys.exit(code)`` gives: None 0, an int itself, anything else printed and 1."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code & 0xFF
    print(code, file=sys.stderr)
    return 1


def _program() -> NoReturn:
    """Run ``sys.argv`` as the program and end the process with its status.

    The end does not go through Python's interpreter teardown: that takes seconds with numba,
    pandas and pyarrow loaded, and CPython puts SIGINT and SIGTERM back to their default action
    before it (``_PySignal_Fini``, which ``Py_FinalizeEx`` calls before destroying modules), so an
    interrupt there killed the process with -2 instead of status 130. Instead, once the command
    has returned, any interrupt exits 130 at once (``interrupts.on_late``); the registered
    ``atexit`` functions run as Python's exit would run them, then ``os._exit`` ends the process.
    An interrupt after the command committed its output thus also exits 130, the file complete."""
    interrupts.install()
    for stream in (sys.stdout, sys.stderr):  # a line that the terminal's encoding cannot show is
        stream.reconfigure(errors="backslashreplace")  # escaped, never a failure after the commit
    try:
        rc = _command(None)
        interrupts.on_late = _exit_now  # no call: nothing between the command and this can be lost
    except KeyboardInterrupt:  # an interrupt between the command's end and the line above
        interrupts.on_late = _exit_now
        rc = 130
    except SystemExit as exc:  # argparse's --help; Python's own rule for the status
        interrupts.on_late = _exit_now
        rc = _exit_status(exc.code)
    except Exception:  # a defect: Python's own report (the traceback) and status 1
        interrupts.on_late = _exit_now
        sys.excepthook(*sys.exc_info())
        rc = 1
    if rc == 130 or interrupts.requested():
        _exit_now()
    atexit._run_exitfuncs()  # logging, multiprocessing, Rerun, ...: an interrupt still exits 130 here
    if not _flush() and rc == 0:
        rc = 120  # what Python's own exit reports when stdout cannot be written
    os._exit(rc)


def main(argv=None) -> int:
    """Run the command line ``argv`` and return its exit status. SIGINT and SIGTERM stop it with
    status 130, leaving no partial output (see :mod:`gridnav.interrupts`); the caller's signal
    handlers are put back. With ``argv`` None (the ``gridnav`` program) it does not return: the
    process exits with the status, 130 for any interrupt after the start of ``main``."""
    if argv is None:
        _program()
    previous = interrupts.install()
    try:
        return _command(argv)
    finally:
        held = signal.pthread_sigmask(signal.SIG_BLOCK, interrupts.SIGNALS)
        interrupts.restore(previous)
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


if __name__ == "__main__":
    sys.exit(main())
