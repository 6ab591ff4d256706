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


def _default_distance(size: int, default: float = 8.0) -> float:
    """The default start-goal distance, lowered to what a small grid can hold."""
    return min(default, max(size - 1, 0) * 2**0.5)


def dataset_config_from_args(args):
    """A DatasetConfig from --preset plus the explicit flags (shared by commands that generate)."""
    from .dataset import DatasetConfig, preset

    base = preset(args.preset) if getattr(args, "preset", None) else DatasetConfig(runs=1000)
    world_fields = {"size": "size", "obstacle_prob": "obstacle_prob", "walls": "wall_count",
                    "wall_min_len": "wall_min_len", "wall_max_len": "wall_max_len",
                    "min_distance": "min_start_goal_distance", "diagonal": "diagonal"}
    world_kw = {f: getattr(args, a) for a, f in world_fields.items() if getattr(args, a, None) is not None}
    if "size" in world_kw and "min_start_goal_distance" not in world_kw:
        world_kw["min_start_goal_distance"] = _default_distance(world_kw["size"], base.world.min_start_goal_distance)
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

    if args.seed < 0:
        raise UsageError(f"--seed: {args.seed} must be >= 0")
    config = WorldConfig(size=args.size, obstacle_prob=args.obstacle_prob, wall_count=args.walls,
                         diagonal=args.diagonal, min_start_goal_distance=_default_distance(args.size))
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


# ----------------------------------------------------------------------------- evaluate

def _parser_evaluate(sub):
    p = sub.add_parser("evaluate", help="closed-loop success, SPL and collisions of a policy in new worlds")
    p.add_argument("--policy", required=True, help="expert, random, or a model directory from `gridnav train`")
    p.add_argument("--worlds", type=_positive_int, default=1000)
    p.add_argument("--backend", default="grid", help="grid (default) or physics")
    p.add_argument("--diagonal", default="free", help="grid rule: free (default) or no-corner-cut")
    p.add_argument("--walls", type=_int, default=0)
    p.add_argument("--on-collision", default="end", help="end (default, as the paper) or stay")
    p.add_argument("--seed", type=_int, default=0)
    p.add_argument("--out", type=Path, help="markdown report")
    p.add_argument("--json", type=Path, help="metrics as JSON")


def load_policy(spec: str, seed: int = 0):
    """``expert``, ``random`` or a saved model directory -> a Policy."""
    from .evaluate import ExpertPolicy, ModelPolicy, RandomPolicy

    if spec == "expert":
        return ExpertPolicy()
    if spec == "random":
        return RandomPolicy(seed)
    if not Path(spec).is_dir():
        raise UsageError(f"--policy: {spec!r} is not expert, random, or a model directory")
    from .models import load_model

    return ModelPolicy(load_model(spec))


def _check_out_file(path: Path | None, flag: str) -> None:
    if path is not None and path.is_dir():
        raise UsageError(f"{flag}: {str(path)!r} is a folder; give a file path")


def metrics_table(rows: dict[str, dict]) -> str:
    """A markdown table of summaries, one row per label."""
    head = "| policy | episodes | success | SPL | soft-SPL | collision | loop | timeout | mean steps |"
    lines = [head, "|" + " --- |" * 9]
    for label, m in rows.items():
        ci = m.get("success_rate_ci", [float("nan")] * 2)
        lines.append(f"| {label} | {m['episodes']} | {m['success_rate']:.3f} [{ci[0]:.3f}, {ci[1]:.3f}] | "
                     f"{m['spl']:.3f} | {m['soft_spl']:.3f} | {m['collision_rate']:.3f} | {m['loop_rate']:.3f} | "
                     f"{m['timeout_rate']:.3f} | {m['mean_steps']:.1f} |")
    return "\n".join(lines)


def deviation_table(rows: dict[str, dict]) -> str:
    """Success by how far the optimal path strays from the straight start-goal line."""
    from .evaluate import DEVIATION_BUCKETS

    lines = ["| policy | " + " | ".join(f"dev {b}: success (n)" for b in DEVIATION_BUCKETS) + " |",
             "|" + " --- |" * (1 + len(DEVIATION_BUCKETS))]
    for label, m in rows.items():
        cells = [f"{m['by_deviation'][b]['success_rate']:.3f} ({m['by_deviation'][b]['episodes']})"
                 for b in DEVIATION_BUCKETS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cmd_evaluate(args) -> int:
    import json

    from .evaluate import EvalConfig, evaluate
    from .files import write_text_atomic
    from .world import WorldConfig

    _check_out_file(args.out, "--out")
    _check_out_file(args.json, "--json")
    config = EvalConfig(backend=args.backend, diagonal=args.diagonal, on_collision=args.on_collision)
    world = WorldConfig(wall_count=args.walls, diagonal=config.expert_rule)
    policy = load_policy(args.policy, args.seed)
    progress = Progress("evaluate", "episode")
    try:
        summary, _ = evaluate(policy, world, args.worlds, args.seed, config, progress=progress)
    finally:
        progress.close()
    label = f"{policy.name} ({args.backend})"
    text = metrics_table({label: summary}) + "\n\n" + deviation_table({label: summary})
    print(text)
    if args.out:
        write_text_atomic(args.out, f"# Closed-loop evaluation\n\n{args.worlds} worlds, walls {args.walls}, "
                                    f"seed {args.seed}\n\n{text}\n")
    if args.json:
        record = {"policy": args.policy, "backend": args.backend, "walls": args.walls, "seed": args.seed, **summary}
        write_text_atomic(args.json, json.dumps(record, indent=2))
    return 0


# ----------------------------------------------------------------------------- record, video

def _rollout_flags(p, episodes: int):
    p.add_argument("--policy", default="expert", help="expert (default), random, or a model directory")
    p.add_argument("--backend", default="grid", help="grid (default) or physics")
    p.add_argument("--episodes", type=_positive_int, default=episodes)
    p.add_argument("--seed", type=_int, default=0, help="evaluation worlds' seed (and the random policy's)")
    p.add_argument("--walls", type=_int, default=0)
    p.add_argument("--diagonal", default="free", help="grid rule: free (default) or no-corner-cut")


def _rollouts(args):
    """(tracks, EvalConfig, policy name) of ``args.episodes`` fresh worlds, with both ray sets."""
    from viz.scene import build_tracks

    from .evaluate import EvalConfig, eval_worlds, run_episodes
    from .world import WorldConfig

    config = EvalConfig(backend=args.backend, diagonal=args.diagonal)
    worlds = eval_worlds(WorldConfig(wall_count=args.walls, diagonal=config.expert_rule), args.episodes, args.seed)
    policy = load_policy(args.policy, args.seed)
    progress = Progress("episodes", "episode")
    try:
        episodes = run_episodes(policy, worlds, config, progress=progress)
    finally:
        progress.close()
    return build_tracks(episodes, config), config, policy.name


def _n_episodes(tracks) -> str:
    return f"{len(tracks)} episode" + ("" if len(tracks) == 1 else "s")


def _outcomes(tracks) -> str:
    from collections import Counter

    return ", ".join(f"{n} {k}" for k, n in Counter(t.episode.outcome for t in tracks).most_common())


def _parser_record(sub):
    p = sub.add_parser("record", help="log episodes with their sensor rays to a Rerun .rrd")
    _rollout_flags(p, 5)
    p.add_argument("--layout", default="tree", help="tree (default: one file, episodes/{i}/...) or files (one each)")
    p.add_argument("--out", required=True, type=Path, help="the .rrd file (parent folders are created)")


def cmd_record(args) -> int:
    from viz.record import RecordConfig, record_episodes

    from .evaluate import EvalConfig
    from .files import check_out_path

    check_out_path(args.out, ".rrd")
    EvalConfig(backend=args.backend, diagonal=args.diagonal)  # bad values fail before any work
    rconfig = RecordConfig(layout=args.layout)
    t0 = time.perf_counter()
    tracks, _, name = _rollouts(args)
    progress = Progress("record", "episode")
    try:
        files = record_episodes(tracks, args.out, rconfig, progress=progress)
    finally:
        progress.close()
    size = sum(f.stat().st_size for f in files)
    print(f"{_n_episodes(tracks)} ({name}, {args.backend}): {_outcomes(tracks)}; "
          f"{size / 1e6:.1f} MB in {time.perf_counter() - t0:.2f} s")
    for f in files:
        print(f"-> {f}   (open with: rerun {f})")
    return 0


def _parser_video(sub):
    p = sub.add_parser("video", help="render episodes to an H.264 mp4 (top-down and/or 3D)")
    _rollout_flags(p, 2)
    p.add_argument("--view", default="both", help="topdown, 3d or both (default, side by side)")
    p.add_argument("--fps", type=_float, default=10.0)
    p.add_argument("--width", type=_int, help="frame width (even; default 960 for both, else 640)")
    p.add_argument("--height", type=_int, default=480, help="frame height (even; default 480)")
    p.add_argument("--frames-per-step", type=_int, default=1, help="frames per move (more: smoother motion)")
    p.add_argument("--rays", default="own", help="own (the backend's, default), grid, physics or both")
    p.add_argument("--out", required=True, type=Path, help="the .mp4 file (parent folders are created)")


def cmd_video(args) -> int:
    from viz.video import VideoConfig, write_video

    from .evaluate import EvalConfig
    from .files import check_out_path

    check_out_path(args.out, ".mp4")
    EvalConfig(backend=args.backend, diagonal=args.diagonal)
    width = args.width if args.width is not None else (960 if args.view == "both" else 640)
    vconfig = VideoConfig(view=args.view, width=width, height=args.height, fps=args.fps,
                          frames_per_step=args.frames_per_step, rays=args.rays)
    t0 = time.perf_counter()
    tracks, _, name = _rollouts(args)
    progress = Progress("video", "frame")
    try:
        info = write_video(tracks, args.out, vconfig, progress=progress)
    finally:
        progress.close()
    dt = time.perf_counter() - t0
    print(f"{_n_episodes(tracks)} ({name}, {args.backend}): {_outcomes(tracks)}; {info.frames} frames "
          f"{info.width}x{info.height} at {info.fps:g} fps ({info.codec}) in {dt:.2f} s -> {info.path}")
    return 0


# ----------------------------------------------------------------------------- fidelity

_PHYSICS_FLAGS = {"agent_radius": "agent_radius", "speed": "max_speed", "dt": "dt", "substeps": "substeps",
                  "sensor_range": "sensor_range", "ray_radius": "ray_radius", "noise": "sensor_noise_std"}


def _parser_fidelity(sub):
    p = sub.add_parser("fidelity", help="grid vs physics: sensor agreement, the expert in physics, label changes")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--preset", help="paper-3k, paper-10k or paper-10k-3walls (generated in memory)")
    src.add_argument("--data", type=Path, help="a Parquet dataset written by `gridnav generate`")
    src.add_argument("--map", type=Path, help="an ASCII map file (# blocked, . free, S start, G goal; north up)")
    p.add_argument("--runs", type=_positive_int, help="with --preset: only this many runs")
    p.add_argument("--seed", type=_int, help="with --preset: the dataset seed; it also seeds sampling and noise")
    p.add_argument("--agent-radius", type=_float, help="cells (default 0.3)")
    p.add_argument("--speed", type=_float, help="cells per simulated second (default 3)")
    p.add_argument("--dt", type=_float, help="control period, simulated seconds (default 0.1)")
    p.add_argument("--substeps", type=_int, help="pymunk steps per control period (default 2)")
    p.add_argument("--sensor-range", type=_float, help="cells (default unlimited)")
    p.add_argument("--ray-radius", type=_float, help="sensor ray thickness, cells (default 0)")
    p.add_argument("--noise", type=_float, help="sensor noise std, cells (default 0)")
    p.add_argument("--samples-per-move", type=_int, default=1, help="trajectory points per arrived move (default 1)")
    p.add_argument("--out", required=True, type=Path, help="report folder (created)")
    p.add_argument("--json", type=Path, help="also write the summary JSON here")


def cmd_fidelity(args) -> int:
    import physics  # imported only by this command

    from .dataset import load_dataset
    from .world import GridWorld

    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out: {str(args.out)!r} exists and is not a folder")
    _check_out_file(args.json, "--json")
    for flag, path in (("--out", args.out), ("--json", args.json.parent if args.json else None)):
        while path is not None and not path.exists() and path != path.parent:
            path = path.parent
        if path is not None and not path.is_dir():
            raise UsageError(f"{flag}: {str(path)!r} is a file, not a folder")
    if args.preset is None and (args.runs is not None or args.seed is not None):
        raise UsageError("--runs/--seed: only with --preset")
    kw = {f: getattr(args, a) for a, f in _PHYSICS_FLAGS.items() if getattr(args, a) is not None}
    pcfg = physics.PhysicsConfig(**kw)
    fcfg = physics.FidelityConfig(physics=pcfg, samples_per_move=args.samples_per_move,
                                  seed=args.seed if args.seed is not None else 0)
    if args.map is not None:
        try:
            text = args.map.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise UsageError(f"--map: cannot read {str(args.map)!r} ({type(exc).__name__})") from None
        source, label = GridWorld.from_ascii(text), f"map {args.map}"
    elif args.data is not None:
        source, label = load_dataset(args.data), f"dataset {args.data}"
    else:
        config = dataset_config_from_args(args)
        source, label = config, f"preset {args.preset} ({config.runs} runs, seed {config.seed})"
    progress = Progress("fidelity")
    t0 = time.perf_counter()
    try:
        s, paths = physics.fidelity_report(source, args.out, fcfg, args.json, progress, label)
    finally:
        progress.close()
    pct = lambda v: "n/a" if v is None or v != v else f"{100 * v:.2f}%"  # noqa: E731
    ec, lab = s["expert_completion"], s["labels"]
    print(f"{label}: {s['runs']} runs, {s['states']} labelled states, {s['trajectory_samples']} trajectory "
          f"samples in {time.perf_counter() - t0:.1f} s")
    print(f"exact sensor agreement at labelled states: axis {pct(s['axis_agreement'])}, "
          f"diagonal {pct(s['diagonal_agreement'])}")
    print(f"along trajectories: axis {pct(s['trajectory_axis_agreement'])}, "
          f"diagonal {pct(s['trajectory_diagonal_agreement'])}")
    print(f"expert collision-free completion in physics: free {pct(ec['free'])}, "
          f"no-corner-cut {pct(ec['no-corner-cut'])}")
    print(f"free labels not optimal under no-corner-cut: {lab['changed']} of {lab['rows']} "
          f"({pct(lab['changed_fraction'])}), {lab['illegal']} of them squeezes")
    print(f"-> {args.out / 'report.md'} (+ {len(paths) - 1} more files)")
    return 0


# ----------------------------------------------------------------------------- main

COMMANDS = ("generate", "world", "info", "evaluate", "demo", "record", "video", "fidelity")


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
    except OSError as exc:  # e.g. permission denied, disk full: one line, not a traceback
        print(f"gridnav: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gridnav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
