"""Command-line values: number parsers, the one-line parser, checks no library call makes,
flags turned into library objects (a DatasetConfig, a Policy), and the terminal progress bar."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from ..errors import GridnavError


class UsageError(GridnavError):
    """A command-line value that no library call checks."""


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage first by default)
        raise UsageError(message)


def positive_int(text: str) -> int:
    """An argparse type: an integer > 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def integer(text: str) -> int:
    """An argparse type: any integer (the library checks its range)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def number(text: str) -> float:
    """An argparse type: any float (the library checks its range)."""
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


def register_backends() -> None:
    """Import the backend packages so that each registers its backend in
    :mod:`gridnav.backend` (today: ``physics`` registers "physics")."""
    import physics  # noqa: F401


# ----------------------------------------------------------------------------- output paths

def check_out_folder(path: Path, flag: str = "--out") -> None:
    """Refuse an output folder path that exists as something else than a folder."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag}: {str(path)!r} exists and is not a folder")


def check_out_file(path: Path | None, flag: str) -> None:
    """Refuse, before any work, an output file path that is a folder or lies under a file."""
    if path is not None:
        from ..files import check_out_path

        check_out_path(path, flag=flag)


def check_model_out(path: Path) -> None:
    """Refuse a model folder path that is a file, or a non-empty folder holding no gridnav model."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"--out: {str(path)!r} is a file; give a folder for the model")
    if path.is_dir() and any(path.iterdir()) and not (path / "manifest.json").is_file():
        raise UsageError(f"--out: {str(path)!r} is not empty and holds no gridnav model; refusing to overwrite it")


# ----------------------------------------------------------------------------- flags -> objects

def default_distance(size: int, default: float = 8.0) -> float:
    """The default start-goal distance, lowered to what a small grid can hold."""
    return min(default, max(size - 1, 0) * 2**0.5)


def dataset_config_from_args(args):
    """A DatasetConfig from --preset plus the explicit flags (shared by commands that generate)."""
    from ..dataset import DatasetConfig, preset

    base = preset(args.preset) if getattr(args, "preset", None) else DatasetConfig(runs=1000)
    world_fields = {"size": "size", "obstacle_prob": "obstacle_prob", "walls": "wall_count",
                    "wall_min_len": "wall_min_len", "wall_max_len": "wall_max_len",
                    "min_distance": "min_start_goal_distance", "diagonal": "diagonal"}
    world_kw = {f: getattr(args, a) for a, f in world_fields.items() if getattr(args, a, None) is not None}
    if "size" in world_kw and "min_start_goal_distance" not in world_kw:
        world_kw["min_start_goal_distance"] = default_distance(world_kw["size"], base.world.min_start_goal_distance)
    world = replace(base.world, **world_kw) if world_kw else base.world
    kw = {f: getattr(args, f) for f in ("runs", "seed", "workers", "expert") if getattr(args, f, None) is not None}
    return replace(base, world=world, **kw)


def load_policy(spec: str, seed: int = 0, features: str | None = None):
    """``expert``, ``random`` or a saved model directory -> a Policy; with ``features``, the
    model must have been trained on that feature set."""
    from ..evaluate import ExpertPolicy, ModelPolicy, RandomPolicy

    if spec == "expert":
        return ExpertPolicy()
    if spec == "random":
        return RandomPolicy(seed)
    if not Path(spec).is_dir():
        raise UsageError(f"--policy: {spec!r} is not expert, random, or a model directory")
    from ..features import check_feature_set
    from ..models import load_model

    model = load_model(spec)
    if features is not None:
        check_feature_set(features)
        model.check_feature_set(features)
    return ModelPolicy(model)


def parse_params(items) -> dict:
    """``--param key=value`` pairs; values are JSON when they parse (10, 0.5, [64, 32]), else text."""
    import json

    params = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--param: {item!r} is not key=value")
        try:
            params[key] = json.loads(text)
        except json.JSONDecodeError:
            params[key] = text
    return params
