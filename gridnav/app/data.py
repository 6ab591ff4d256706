"""The commands about worlds and datasets: ``generate``, ``world``, ``info``."""

from __future__ import annotations

import time
from pathlib import Path

from .args import (
    Progress, UsageError, add_ray_flag, add_rays_flag, check_out_file, dataset_config_from_args, default_distance,
    executor_from_args, int_in, number_in, out_file, probability, runs, seed, size, walls, workers,
)
from .mapfiles import read_map
from .reports import describe_dataset


def parser_generate(sub):
    p = sub.add_parser("generate", help="generate a labelled expert dataset")
    p.add_argument("--preset", help="paper-3k, paper-10k or paper-10k-3walls (flags override it)")
    p.add_argument("--runs", type=runs)
    p.add_argument("--size", type=size, help="grid side in cells")
    p.add_argument("--obstacle-prob", type=probability)
    p.add_argument("--walls", type=walls)
    p.add_argument("--wall-min-len", type=int_in(1, 1000, "wall_min_len"))
    p.add_argument("--wall-max-len", type=int_in(1, 1000, "wall_max_len"))
    p.add_argument("--min-distance", type=number_in(0.0, 1413.0, field="min_start_goal_distance"))
    p.add_argument("--diagonal", choices=None, help="free (default) or no-corner-cut")
    p.add_argument("--expert", help="which optimal path labels each run: paper (the paper's A*, the presets' "
                                    "default), bearing (the optimal move nearest the goal bearing; the default "
                                    "without a preset) or astar-goal (gridnav's reverse A*, datasets before 0.2)")
    p.add_argument("--seed", type=seed)
    p.add_argument("--workers", type=workers)
    p.add_argument("--format", help="parquet (default) or csv")
    p.add_argument("--out", required=True, type=out_file, help="output file (parent folders are created)")
    add_rays_flag(p, "per row (columns sensor_0 .. sensor_{rays-1}; default 8)")
    add_ray_flag(p)
    p.add_argument("--map", type=Path, help="a map file (MovingAI .map, ROS .yaml, .png/.pgm, ASCII): every run is "
                   "the map with a start and goal drawn on it by the seed, --min-distance apart (default a quarter "
                   "of the shorter side); Parquet only, its metadata records the map")


MAP_UNUSED = ("preset", "size", "obstacle_prob", "walls", "wall_min_len", "wall_max_len")
"""The flags of random worlds, which ``generate --map`` refuses."""


def _map_config(args):
    """The DatasetConfig of ``generate --map``: the map's record, the rule, runs, seed, expert."""
    from dataclasses import replace

    from ..dataset import DatasetMap
    from ..maps import MapSampler

    given = next((f for f in MAP_UNUSED if getattr(args, f, None) is not None), None)
    if given is not None:
        raise UsageError(f"--{given.replace('_', '-')}: not used with --map (the map is every run's world)")
    if args.format == "csv" or (args.format is None and args.out.suffix.lower() == ".csv"):
        raise UsageError("--format: a dataset on a map is Parquet (its metadata records the map; CSV has none)")
    least, args.min_distance = args.min_distance, None
    config = dataset_config_from_args(args)
    gmap = read_map(args.map)
    MapSampler(gmap, config.world.diagonal)  # a map without two connected free cells fails now
    return replace(config, map=DatasetMap.of(gmap, least))


def cmd_generate(args) -> int:
    from ..dataset import write_dataset

    config = _map_config(args) if args.map is not None else dataset_config_from_args(args)
    formats = {"parquet": ".parquet", "csv": ".csv"}
    check_out_file(args.out, "--out", formats.get(args.format, (".parquet", ".csv")), inputs=[args.map])
    progress = Progress("generate")
    t0 = time.perf_counter()
    try:
        with executor_from_args(args) as executor:
            path, rows = write_dataset(config, args.out, format=args.format, progress=progress, executor=executor)
    finally:
        progress.close()
    dt = time.perf_counter() - t0
    print(f"{config.runs} runs, {rows} rows ({rows / config.runs:.2f} per run) in {dt:.2f} s "
          f"({rows / dt:,.0f} rows/s) -> {path}")
    return 0


def parser_world(sub):
    p = sub.add_parser("world", help="print one random world with its expert path")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--walls", type=walls, default=0)
    p.add_argument("--size", type=size, default=20)
    p.add_argument("--obstacle-prob", type=probability, default=0.1)
    p.add_argument("--diagonal", default="free")
    p.add_argument("--expert", default="bearing", help="whose optimal path to draw: "
                   "paper, bearing or astar-goal (default bearing, the default of `generate` outside the presets)")
    p.add_argument("--map", type=Path, help="a map file (MovingAI .map, ROS .yaml, .png/.pgm, ASCII): start and goal "
                   "drawn on it by the seed, a quarter of its shorter side apart (--size, --walls, --obstacle-prob unused)")


def cmd_world(args) -> int:
    import numpy as np

    from ..dataset import expert_path
    from ..world import WorldConfig, generate_world

    if args.seed < 0:
        raise UsageError(f"--seed: {args.seed} must be >= 0")
    config = WorldConfig(size=args.size, obstacle_prob=args.obstacle_prob, wall_count=args.walls,
                         diagonal=args.diagonal, min_start_goal_distance=default_distance(args.size))
    if args.map is not None:
        from ..maps import draw_world

        world = draw_world(read_map(args.map), np.random.default_rng(args.seed), config.diagonal)
    else:
        world = generate_world(config, np.random.default_rng(args.seed))
    path = expert_path(world, args.expert, config.diagonal)
    cost = sum(float(np.hypot(b[0] - a[0], b[1] - a[1])) for a, b in zip(path, path[1:]))
    print(world.render(path))
    print(f"start {world.start}  goal {world.goal}  moves {len(path) - 1}  cost {cost:.3f}  expert {args.expert}  "
          f"(S start, G goal, * path, # blocked; north up)")
    return 0


def parser_info(sub):
    p = sub.add_parser("info", help="summarise a dataset file")
    p.add_argument("file", type=Path)


def cmd_info(args) -> int:
    from ..dataset import dataset_config, load_dataset

    df = load_dataset(args.file)
    print(describe_dataset(df))
    config = dataset_config(df)
    if config is not None:
        recorded = "expert" in df.attrs["gridnav"]["config"]
        print(f"expert {config.expert}" + ("" if recorded else "  (not recorded: written before the field, "
                                                              "so the expert of that time)"))
    from ..dataset import frame_rays

    print(f"rays {frame_rays(df)}" + ("  (float64 readings)" if frame_rays(df) != 8 else ""))
    if config is not None and config.map is not None:
        m = config.map
        print(f"map {m.name} ({m.width} x {m.height}, sha256 {m.sha256}), start-goal distance >= {m.min_distance:g}")
    return 0
