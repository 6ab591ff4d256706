"""The ``gridnav`` command: parses arguments, calls the library, prints.

Every subcommand has a ``_parser_<name>`` function that declares its flags and a
``cmd_<name>`` handler. Library errors (GridnavError) and bad flags become one line on stderr
and exit status 2; heavy modules (torch, pymunk, rerun, cv2) are imported inside the command
that needs them.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path

from .errors import ConfigError, GridnavError


class UsageError(GridnavError):
    """A command-line value that no library call checks."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage first by default)
        raise UsageError(message)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


class Progress:
    """A tqdm bar on a terminal (stderr), silent otherwise; callable as progress(done, total)."""

    def __init__(self, desc: str, unit: str = "run"):
        self.desc, self.unit, self.bar = desc, unit, None

    def __call__(self, done: int, total: int) -> None:
        if not sys.stderr.isatty():
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.desc, unit=self.unit, leave=False)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ----------------------------------------------------------------------------- generate

def _parser_generate(sub):
    p = sub.add_parser("generate", help="generate a labelled expert dataset")
    p.add_argument("--preset", help="paper-3k, paper-10k or paper-10k-3walls (flags override it)")
    p.add_argument("--runs", type=_positive_int)
    p.add_argument("--size", type=_int)
    p.add_argument("--obstacle-prob", type=_float)
    p.add_argument("--walls", type=_int)
    p.add_argument("--wall-min-len", type=_int)
    p.add_argument("--wall-max-len", type=_int)
    p.add_argument("--min-distance", type=_float)
    p.add_argument("--diagonal", choices=None, help="free (default) or no-corner-cut")
    p.add_argument("--seed", type=_int)
    p.add_argument("--workers", type=_int)
    p.add_argument("--format", help="parquet (default) or csv")
    p.add_argument("--out", required=True, type=Path, help="output file (parent folders are created)")


def dataset_config_from_args(args):
    """A DatasetConfig from --preset plus the explicit flags (shared by commands that generate)."""
    from .dataset import DatasetConfig, preset

    base = preset(args.preset) if getattr(args, "preset", None) else DatasetConfig(runs=1000)
    world_fields = {"size": "size", "obstacle_prob": "obstacle_prob", "walls": "wall_count",
                    "wall_min_len": "wall_min_len", "wall_max_len": "wall_max_len",
                    "min_distance": "min_start_goal_distance", "diagonal": "diagonal"}
    world_kw = {f: getattr(args, a) for a, f in world_fields.items() if getattr(args, a, None) is not None}
    world = replace(base.world, **world_kw) if world_kw else base.world
    kw = {f: getattr(args, f) for f in ("runs", "seed", "workers") if getattr(args, f, None) is not None}
    return replace(base, world=world, **kw)


def cmd_generate(args) -> int:
    from .dataset import write_dataset

    config = dataset_config_from_args(args)
    progress = Progress("generate")
    t0 = time.perf_counter()
    try:
        path, rows = write_dataset(config, args.out, format=args.format, progress=progress)
    finally:
        progress.close()
    dt = time.perf_counter() - t0
    print(f"{config.runs} runs, {rows} rows ({rows / config.runs:.2f} per run) in {dt:.2f} s "
          f"({rows / dt:,.0f} rows/s) -> {path}")
    return 0


# ----------------------------------------------------------------------------- world

def _parser_world(sub):
    p = sub.add_parser("world", help="print one random world with its expert path")
    p.add_argument("--seed", type=_int, default=0)
    p.add_argument("--walls", type=_int, default=0)
    p.add_argument("--size", type=_int, default=20)
    p.add_argument("--obstacle-prob", type=_float, default=0.1)
    p.add_argument("--diagonal", default="free")


def cmd_world(args) -> int:
    import numpy as np

    from .expert import astar_with_cost
    from .world import WorldConfig, generate_world

    far = max(args.size - 1, 0) * 2**0.5  # small worlds cannot hold the default distance of 8
    config = WorldConfig(size=args.size, obstacle_prob=args.obstacle_prob, wall_count=args.walls,
                         diagonal=args.diagonal, min_start_goal_distance=min(8.0, far))
    world = generate_world(config, np.random.default_rng(args.seed))
    path, cost = astar_with_cost(world.occupancy, world.start, world.goal, config.diagonal)
    print(world.render(path))
    print(f"start {world.start}  goal {world.goal}  moves {len(path) - 1}  cost {cost:.3f}  "
          f"(S start, G goal, * path, # blocked; north up)")
    return 0


# ----------------------------------------------------------------------------- info

def _parser_info(sub):
    p = sub.add_parser("info", help="summarise a dataset file")
    p.add_argument("file", type=Path)


def describe_dataset(df) -> str:
    """A few lines: rows, runs, rows per run, config, action histogram."""
    import json

    from .directions import NAMES

    runs = df["run_id"].nunique()
    lines = [f"rows {len(df)}  runs {runs}  rows/run {len(df) / max(runs, 1):.2f}"]
    meta = df.attrs.get("gridnav")
    if meta:
        lines.append(f"config {json.dumps(meta['config'])}  (gridnav {meta.get('gridnav_version', '?')})")
    else:
        lines.append("config (not recorded: CSV files carry no metadata)")
    counts = df["action"].value_counts().reindex(range(8), fill_value=0)
    total = max(int(counts.sum()), 1)
    lines.append("actions " + "  ".join(f"{NAMES[i]} {counts[i]} ({counts[i] / total:.1%})" for i in range(8)))
    return "\n".join(lines)


def cmd_info(args) -> int:
    from .dataset import load_dataset

    print(describe_dataset(load_dataset(args.file)))
    return 0


# ----------------------------------------------------------------------------- demo

def _parser_demo(sub):
    p = sub.add_parser("demo", help="the main job: a small dataset, its summary and one world")
    p.add_argument("--runs", type=_positive_int, default=1000)
    p.add_argument("--seed", type=_int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/demo"))


def cmd_demo(args) -> int:
    from .dataset import DatasetConfig, rebuild_world, write_dataset, load_dataset
    from .expert import astar

    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out: {str(args.out)!r} exists and is not a folder")
    config = DatasetConfig(runs=args.runs, seed=args.seed)
    progress = Progress("dataset")
    t0 = time.perf_counter()
    try:
        path, rows = write_dataset(config, args.out / "dataset.parquet", progress=progress)
    finally:
        progress.close()
    print(f"dataset: {config.runs} runs, {rows} rows in {time.perf_counter() - t0:.2f} s -> {path}")
    print(describe_dataset(load_dataset(path)))
    world = rebuild_world(config, 0)
    print("\nrun 0 with the expert's path (S start, G goal, * path, # blocked; north up):")
    print(world.render(astar(world.occupancy, world.start, world.goal, config.world.diagonal)))
    return 0


# ----------------------------------------------------------------------------- main

COMMANDS = ("generate", "world", "info", "demo")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gridnav", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        globals()[f"_parser_{name.replace('-', '_')}"](sub)
    return parser


def _terminate(signum, frame):  # let `kill` unwind like Ctrl-C, so partial files are removed
    raise KeyboardInterrupt


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    try:
        args = build_parser().parse_args(argv)
        return globals()[f"cmd_{args.command.replace('-', '_')}"](args)
    except (GridnavError, ConfigError) as exc:
        print(f"gridnav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gridnav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
