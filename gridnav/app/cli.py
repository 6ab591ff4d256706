"""The ``gridnav`` command: parses arguments, calls the library, prints.

Every subcommand has a ``parser_<name>`` function that declares its flags and a ``cmd_<name>``
handler, in the module of its concept (:mod:`.data`, :mod:`.learning`, :mod:`.rollouts`,
:mod:`.studies`, :mod:`.demo`, :mod:`.rl`). Library errors (GridnavError) and bad flags become one line on
stderr and exit status 2; heavy modules (torch, pymunk, rerun, cv2) are imported inside the
command that needs them.
"""

from __future__ import annotations

import argparse
import signal
import sys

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


def _terminate(signum, frame):  # let `kill` unwind like Ctrl-C, so partial files are removed
    raise KeyboardInterrupt


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    try:
        args = build_parser().parse_args(argv)
        return getattr(COMMANDS[args.command], f"cmd_{args.command}")(args)
    except (GridnavError, ConfigError) as exc:
        print(f"gridnav: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. permission denied, disk full: one line, not a traceback
        print(f"gridnav: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gridnav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
