"""Command-line values: number parsers, the one-line parser, checks no library call makes,
flags turned into library objects (a DatasetConfig, a Policy), and the terminal progress bar."""

from __future__ import annotations

import argparse
import math
import os
import sys
from contextlib import ExitStack, contextmanager
from contextvars import ContextVar
from dataclasses import replace
from pathlib import Path

from ..errors import GridnavError
from ..files import check_out_dir, check_out_path, is_lock_name, output_lock
from ..maps import ros_image
from ..validate import MAX_MODEL_SEED, MAX_SEED, MAX_SIZE


class UsageError(GridnavError):
    """A command-line value that no library call checks."""


class Parser(argparse.ArgumentParser):
    def add_argument(self, *args, **kwargs):  # a number flag's help states its range
        name = getattr(kwargs.get("type"), "__name__", "")
        if name.startswith(("integer in", "number in")):
            kwargs["help"] = (kwargs["help"] + "; " if kwargs.get("help") else "") + name
        return super().add_argument(*args, **kwargs)

    def error(self, message):  # one line, exit 2 (argparse prints usage first by default)
        raise UsageError(message)


def _parse_int(text: str) -> int:
    try:
        return int(text.strip().replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def _for(field: str) -> str:
    return f" for {field}" if field else ""


def int_in(lo: int, hi: int, field: str = ""):
    """An argparse type: an integer in [lo, hi] (one line naming the range, and the library
    ``field`` the flag sets, otherwise). ``hi`` is the stated maximum of a flag whose work or
    memory grows with it."""
    def parse(text: str) -> int:
        value = _parse_int(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text} is out of range{_for(field)}; expected an integer in [{lo}, {hi}]")
        return value

    parse.__name__ = f"integer in [{lo}, {hi}]"
    return parse


def number_in(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False, field: str = ""):
    """An argparse type: a finite number in the interval (ends open as asked)."""
    where = ("(" if lo_open else "[") + f"{lo:g}, {hi:g}" + (")" if hi_open else "]")

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value) or (value <= lo if lo_open else value < lo) or (value >= hi if hi_open else value > hi):
            raise argparse.ArgumentTypeError(f"{text} is out of range{_for(field)}; expected a finite number in {where}")
        return value

    parse.__name__ = f"number in {where}"
    return parse


RUNS_MAX = 10**8
"""Most runs (worlds driven by the expert) a command generates."""
WORLDS_MAX = 10**6
"""Most evaluation worlds or recorded episodes."""
WALLS_MAX = 1000
"""Most walls per world."""
WORKERS_MAX = 256
"""Most worker processes or threads."""
LOOP_WINDOW_MAX = 10**6
"""Largest loop window (cells); one longer than an episode changes nothing."""

runs = int_in(1, RUNS_MAX, "runs")
worlds = int_in(1, WORLDS_MAX, "worlds")
walls = int_in(0, WALLS_MAX, "wall_count")
size = int_in(2, MAX_SIZE, "size")
workers = int_in(1, WORKERS_MAX, "workers")
loop_window = int_in(0, LOOP_WINDOW_MAX, "loop_window")
probability = number_in(0.0, 1.0, field="obstacle_prob")
seed = int_in(0, MAX_SEED, "seed")
"""An argparse type: a root seed, 0 <= seed <= MAX_SEED (2**63 - 1)."""
model_seed = int_in(0, MAX_MODEL_SEED)
"""An argparse type: the seed of a model's fit, 0 <= seed <= MAX_MODEL_SEED (2**32 - 1)."""

def rays(text: str) -> int:
    """An argparse type: a ray count of :data:`gridnav.sensors.RAYS` (8, 16 or 32)."""
    from ..sensors import RAYS

    value = _parse_int(text)
    if value not in RAYS:
        raise argparse.ArgumentTypeError(f"{text} is not a ray count; expected one of {', '.join(map(str, RAYS))}")
    return value


rays.__name__ = "one of (8, 16, 32)"


def add_rays_flag(p, what: str) -> None:
    """``--rays 8|16|32``: the range sensors of ``what``."""
    p.add_argument("--rays", type=rays, help=f"range sensors {what}: 8 (the paper's), 16 or 32")


positive_int = int_in(1, 2**31 - 1)
"""An argparse type: an integer > 0 (prefer int_in with the flag's own maximum)."""

integer = int_in(-(2**31), 2**31 - 1)
"""An argparse type: an integer that fits 32 bits (prefer int_in with the flag's own range)."""


def number(text: str) -> float:
    """An argparse type: a finite float (prefer number_in with the flag's own range)."""
    return number_in(-1e300, 1e300)(text)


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


def add_ray_flag(p) -> None:
    """``--ray ADDRESS`` on a command whose work fans out (one line per command that has it)."""
    p.add_argument("--ray", metavar="ADDRESS",
                   help="run the work as Ray tasks: 'local' starts a local instance (--workers CPUs if given), "
                        "HOST:PORT or 'auto' joins a cluster started with `ray start --head`; "
                        "needs pip install -e '.[ray]'")


@contextmanager
def executor_from_args(args):
    """The executor ``--ray`` names (closed on exit), or None for the local pool; Ray is
    imported only when the flag is given."""
    address = getattr(args, "ray", None)
    if address is None:
        yield None
        return
    if not address.strip():
        raise UsageError("--ray: give local, auto or HOST:PORT")
    from ..parallel import connect_ray

    executor = connect_ray(address, num_cpus=getattr(args, "workers", None) if address == "local" else None)
    try:
        yield executor
    except BaseException:  # an interrupt or an error: leave Ray at once (its graceful shutdown takes seconds)
        executor.close(abort=True)
        raise
    executor.close()


def register_backends() -> None:
    """Import the backend packages so that each registers its backend in
    :mod:`gridnav.backend` (today: ``physics`` registers "physics")."""
    import physics  # noqa: F401


# ----------------------------------------------------------------------------- output paths

def out_file(text: str) -> Path:
    """An argparse type: an output file name (a name ending in ``/`` is a folder, refused here,
    before Path drops the slash)."""
    if not text or text.endswith(("/", os.sep)):
        raise argparse.ArgumentTypeError(f"{text!r} ends in '/', so it names a folder; give a file path")
    return Path(text)


def _inputs(inputs) -> list[Path]:
    """The input paths of a command (a policy given by kind, such as ``expert``, is none), with
    the image that a ROS map's YAML names."""
    paths = [Path(p) for p in inputs if p is not None and not (isinstance(p, str) and p in POLICY_KINDS)]
    return paths + [image for p in paths if (image := ros_image(p)) is not None]


_HELD: ContextVar[ExitStack | None] = ContextVar("gridnav_outputs_held", default=None)


@contextmanager
def outputs_held():
    """One command's scope: each output that the checks below pass is locked at once (one writer
    per output, :func:`gridnav.files.output_lock`) and stays locked until the scope ends, after
    the command's last rename, however it ends. Outside a scope the checks lock nothing."""
    with ExitStack() as stack:
        token = _HELD.set(stack)
        try:
            yield
        finally:
            _HELD.reset(token)


def _hold(path: Path, flag: str) -> None:
    stack = _HELD.get()
    if stack is not None:
        stack.enter_context(output_lock([path], flag))


def _entries(path: Path) -> list:
    """The entries of folder ``path`` that are content (lock files are not); [] if none."""
    return [e for e in os.scandir(path) if not is_lock_name(e.name)] if path.is_dir() else []


def check_out_folder(path: Path, flag: str = "--out", inputs=(), replaced: bool = False) -> None:
    """Refuse an output folder that exists as something else than a folder, is a dangling symlink
    (or with ``replaced``, the folder replaced whole, any symlink), is the working folder or a
    parent of it, or is, holds or lies inside an input of the command; then lock it."""
    check_out_dir(path, flag=flag, inputs=_inputs(inputs), replaced=replaced)
    _hold(path, flag)


def check_run_folder(path: Path, force: bool, flag: str = "--out", inputs=()) -> None:
    """Refuse an output folder that one run fills whole (its files, models and report belong
    together) when it already holds files, unless ``force``: the command then replaces it whole
    when it has finished. Also :func:`check_out_folder`'s checks, as a folder replaced whole."""
    check_out_folder(path, flag, inputs, replaced=True)
    if not force and _entries(path):
        raise UsageError(f"{flag}: {str(path)!r} already holds files (another run's output?); give a new or "
                         "empty folder, or --force to replace it whole")


def check_report_folder(path: Path, own: tuple[str, ...], force: bool, flag: str = "--out", inputs=(),
                        subfolders: bool = False) -> bool:
    """Refuse a report's output folder that holds anything but that report's own files
    (``own``: another kind of output, such as a model or a dataset, would be mixed with it),
    unless ``force``; True when the command must then replace the folder whole (a re-run over
    the report's own files replaces them together), which a symlink refuses. ``subfolders``:
    folders inside it are not counted (``reports/`` holds the tables and, by the documented
    layout, other reports in ``reports/eda/`` and the like). Also :func:`check_out_folder`'s checks."""
    check_out_folder(path, flag, inputs)
    staging = lambda name: name.startswith(".files.") and name.endswith(".part")  # noqa: E731 (file_set's)
    skip = lambda e: e.name in own or staging(e.name) or (subfolders and e.is_dir() and not e.is_symlink())  # noqa: E731
    foreign = sorted(e.name for e in _entries(path) if not skip(e))
    if foreign and not force:
        raise UsageError(f"{flag}: {str(path)!r} holds {foreign[0]!r}, which is not this report's; give a new "
                         "folder, or --force to replace it whole")
    if foreign:
        check_out_dir(path, flag=flag, replaced=True)
    return bool(foreign)


def check_out_file(path: Path | None, flag: str, suffix: str | tuple[str, ...] = "", inputs=()) -> None:
    """Refuse, before any work, an output file path that is not a regular file or a new path,
    ends in ``/``, has another suffix than the format written, or is (or lies inside) an input
    of the command (see :func:`gridnav.files.check_out_path`); then lock it."""
    if path is not None:
        check_out_path(path, suffix=suffix, flag=flag, inputs=_inputs(inputs))
        _hold(path, flag)


def check_model_out(path: Path, inputs=()) -> None:
    """Refuse a model folder path that is a file, or a non-empty folder holding no gridnav model,
    or one that holds (or is, or lies inside) an input: saving replaces the whole folder."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"--out: {str(path)!r} is a file; give a folder for the model")
    check_out_folder(path, "--out", inputs, replaced=True)
    if _entries(path) and not (path / "manifest.json").is_file():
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
    kw = {f: getattr(args, f) for f in ("runs", "seed", "workers", "expert", "rays") if getattr(args, f, None) is not None}
    return replace(base, world=world, **kw)


POLICY_KINDS = ("expert", "random", "mapping", "bug2", "expert-drive")
"""The policies ``--policy`` names (besides a model or DAgger folder)."""


def final_model_dir(path: Path) -> Path:
    """A model folder itself, or the last ``iteration_N`` of a DAgger output folder."""
    if (path / "manifest.json").is_file():
        return path
    its = sorted((p for p in path.glob("iteration_*") if (p / "manifest.json").is_file()),
                 key=lambda p: int(p.name.rpartition("_")[2]) if p.name.rpartition("_")[2].isdigit() else -1)
    if not its:
        raise UsageError(f"--policy: {str(path)!r} holds no model (manifest.json) and no DAgger iteration_N/")
    return its[-1]


def policy_rays(policy, explicit: int | None) -> int:
    """The ray count to evaluate ``policy`` with: a model's own (its manifest's feature columns;
    an RL policy's environment's), ``explicit`` (``--rays``) where the policy has none, else 8; a
    ``--rays`` that contradicts the model's is a UsageError."""
    own = getattr(getattr(policy, "model", None), "rays", None)
    if own is None:
        own = getattr(getattr(policy, "env_config", None), "rays", None)
    if own is not None and explicit is not None and explicit != own:
        raise UsageError(f"--rays: {explicit}, but the policy {policy.name!r} was trained on {own} rays")
    return explicit if explicit is not None else own if own is not None else 8


def load_policy(spec: str, seed: int = 0, features: str | None = None):
    """``expert``, ``random``, ``mapping``, ``bug2``, ``expert-drive`` (the expert's velocity
    commands, for the physics backend), a saved model directory, a DAgger output
    folder (its final iteration) or an RL policy directory (from ``gridnav rl``) -> a Policy;
    with ``features``, the model must have been trained on (the RL policy must observe) that
    feature set. A GRU folder gives a :class:`gridnav.models.gru.GRUPolicy`, a model on the
    ``egomap`` features a :class:`gridnav.mapfeatures.MapFeaturePolicy`."""
    from ..evaluate import ExpertPolicy, ModelPolicy, RandomPolicy

    if spec == "expert":
        return ExpertPolicy()
    if spec == "random":
        return RandomPolicy(seed)
    if spec in ("mapping", "bug2"):
        from ..policies import Bug2Policy, MappingPolicy

        return MappingPolicy() if spec == "mapping" else Bug2Policy()
    if spec == "expert-drive":  # the A* expert as velocity commands (physics.ExpertDrive)
        from physics import ExpertDrive

        return ExpertDrive()
    if not Path(spec).is_dir():
        raise UsageError(f"--policy: {spec!r} is not {', '.join(POLICY_KINDS)}, or a model, DAgger or RL folder")
    if _is_rl_policy(Path(spec)):  # a folder from `gridnav rl`
        from ..rl.policy import RLPolicy, load_policy as load_rl_policy

        net, meta = load_rl_policy(spec)
        policy = RLPolicy.of(net, meta)
        if features is not None and features != policy.env_config.features:
            raise UsageError(f"--features: the RL policy in {spec!r} observes {policy.env_config.features!r}, not {features!r}")
        return policy
    folder = final_model_dir(Path(spec))
    from ..models.gru import is_gru_folder

    if is_gru_folder(folder):
        from ..models.gru import GRUPolicy, load_gru

        if features is not None and features != "gru":
            raise UsageError(f"--features: {features!r}, but {str(folder)!r} is a GRU (its own step features)")
        return GRUPolicy(load_gru(folder))
    from ..features import check_feature_set
    from ..models import load_model

    model = load_model(folder)
    if features is not None:
        check_feature_set(features)
        model.check_feature_set(features)
    from ..mapfeatures import EGOMAP, MapFeaturePolicy

    if model.feature_set == EGOMAP:
        return MapFeaturePolicy(model)
    return ModelPolicy(model)


def _is_rl_policy(folder: Path) -> bool:
    """Whether ``folder`` is meant as a gridnav RL policy: it holds either of its files (their
    contents are checked when it loads)."""
    from ..rl.policy import META, WEIGHTS

    return (folder / META).exists() or (folder / WEIGHTS).exists()


PARAM_LIMITS: dict[str, tuple[int, int]] = {
    "n_estimators": (1, 5000), "max_iter": (1, 100_000), "max_epochs": (1, 10_000), "n_neighbors": (1, 10_000),
    "batch_size": (1, 10**6), "patience": (1, 10_000), "max_depth": (1, 1000), "max_leaves": (0, 2**16),
    "max_bin": (2, 2**16), "num_parallel_tree": (1, 100), "n_jobs": (1, WORKERS_MAX), "num_threads": (1, WORKERS_MAX),
    "cache_size": (1, 100_000), "leaf_size": (1, 10**6),
}
"""Stated maxima of the model parameters whose work or memory grows with them (--param)."""


def model_params(model: str, items) -> dict:
    """``--param key=value`` overrides for ``model``, each value checked: unknown keys refused,
    work-growing ones held to :data:`PARAM_LIMITS`, and the whole set validated by the model's
    own validation (scikit-learn's parameter constraints, the MLP's checks, XGBoost on a
    16-row fit). UsageError, one line, otherwise."""
    from ..errors import ConfigError
    from ..models import check_model_name, final_estimator, make_model

    check_model_name(model)
    params = parse_params(items)
    for key, value in params.items():
        if key == "hidden_layers":
            if (not isinstance(value, list) or not 1 <= len(value) <= 16
                    or not all(isinstance(w, int) and not isinstance(w, bool) and 1 <= w <= 4096 for w in value)):
                raise UsageError(f"--param: hidden_layers={value!r}; expected a list of 1..16 widths in [1, 4096]")
        elif key in PARAM_LIMITS and value is not None:
            lo, hi = PARAM_LIMITS[key]
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise UsageError(f"--param: {key}={value!r}; expected an integer in [{lo}, {hi}]")
    kw = {k: tuple(v) if k == "hidden_layers" else v for k, v in params.items()}
    try:
        est = final_estimator(make_model(model, **kw))
    except ConfigError as exc:
        raise UsageError(f"--param: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise UsageError(f"--param: {_first_line(exc)}") from None
    if not params:
        return params
    try:
        if hasattr(est, "_check_params"):
            est._check_params()
        elif model == "xgb":
            import numpy as np

            X = np.arange(32, dtype=np.float64).reshape(16, 2)
            est.set_params(n_estimators=1, n_jobs=1).fit(X, np.arange(16) % 3)
        else:
            est._validate_params()
    except Exception as exc:  # the model's own validation: scikit-learn raises InvalidParameterError
        given = ", ".join(f"{k}={v!r}" for k, v in params.items())
        raise UsageError(f"--param: {model} refuses {given}: {_first_line(exc)}") from None
    return params


def trainable_split(df, config, data) -> tuple:
    """The (train, test) rows of ``config``'s split of ``df``, if a model can be trained and
    scored on them: at least 2 rows on each side and 2 moves among the training rows (and, for
    a stratified split, 2 rows of each move); UsageError naming the file otherwise."""
    import numpy as np

    from ..experiments.training import TRAIN_COLUMNS, check_columns, split_indices

    check_columns(df, TRAIN_COLUMNS, f"to train and score (feature set {config.features!r})")
    need = (f"--data: {str(data)!r} has {len(df)} rows; training needs at least 2 rows per split "
            "and 2 distinct actions among the training rows")
    actions = np.asarray(df["action"])
    if len(df) < 4 or (config.stratify and np.bincount(actions, minlength=8)[np.unique(actions)].min() < 2):
        raise UsageError(need + (" (2 rows per action when stratified)" if config.stratify else ""))
    try:
        tr, te = split_indices(df, config.split, config.test_size, config.seed, config.stratify)
    except ValueError as exc:  # scikit-learn: a split too small for test_size
        raise UsageError(f"{need} ({_first_line(exc)})") from None
    if len(tr) < 2 or len(te) < 2 or len(np.unique(actions[tr])) < 2:
        raise UsageError(need)
    return tr, te


def _first_line(exc) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:300] if text else type(exc).__name__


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
