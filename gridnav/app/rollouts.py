"""The commands that drive a policy in fresh worlds: ``evaluate`` (closed-loop metrics),
``record`` (a Rerun .rrd) and ``video`` (an mp4), on the grid or in physics."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from ..backend import backend_spec
from .args import (
    Progress, UsageError, add_ray_flag, add_rays_flag, check_out_file, executor_from_args, int_in, load_policy, loop_window,
    number_in, out_file, policy_rays, register_backends, seed, walls, worlds,
)
from .mapfiles import read_map, read_scenarios
from .reports import evaluation_report, loop_rule, results_tables


def parser_evaluate(sub):
    p = sub.add_parser("evaluate", help="closed-loop success, SPL and collisions of a policy in new worlds")
    p.add_argument("--policy", required=True, help="expert, random, mapping, bug2, expert-drive (velocity commands, physics), "
                   "or a model, DAgger or RL folder")
    p.add_argument("--worlds", type=worlds, default=1000)
    p.add_argument("--backend", default="grid", help="grid (default) or physics")
    p.add_argument("--diagonal", help="grid rule: free (default) or no-corner-cut (the default with --scen, "
                   "the MovingAI benchmarks' rule)")
    p.add_argument("--walls", type=walls, default=0)
    p.add_argument("--map", type=Path, help="a map file (MovingAI .map, ROS .yaml, .png/.pgm, ASCII): --worlds "
                   "starts and goals drawn on it, or with --scen one episode per scenario (grid or physics backend)")
    p.add_argument("--scen", type=Path, help="a MovingAI .scen file of problems on --map (its map name, the "
                   "second field, must be --map's file name)")
    p.add_argument("--scen-any-map", action="store_true",
                   help="with --scen: run its scenarios even if the file names another map than --map's")
    add_agent_radius_flag(p)
    p.add_argument("--episodes-out", type=out_file, help="with --map: one row per episode (.csv or .parquet), "
                   "written as the episodes finish")
    p.add_argument("--on-collision", default="end", help="end (default, as the paper) or stay")
    p.add_argument("--loop-window", type=loop_window, default=5,
                   help="memoryless policies only: re-entering one of the last N cells ends the episode "
                        "as a loop (default 5, the paper's; 0 disables; policies with memory never get it)")
    p.add_argument("--features", help="with a model: the feature set it must have been trained on")
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--out", type=out_file, help="markdown report")
    p.add_argument("--json", type=out_file, help="metrics as JSON")
    add_rays_flag(p, "the backend reads (default: a model's own, else 8)")
    add_ray_flag(p)



def cmd_evaluate(args) -> int:
    import json

    from ..evaluate import EvalConfig, evaluate
    from ..files import write_text_atomic
    from ..world import WorldConfig

    check_out_file(args.out, "--out", ".md", inputs=[args.policy, args.map, args.scen])
    check_out_file(args.json, "--json", ".json", inputs=[args.policy, args.out, args.map, args.scen])
    check_out_file(args.episodes_out, "--episodes-out", (".csv", ".parquet"),
                   inputs=[args.policy, args.out, args.json, args.map, args.scen])
    if (args.scen is not None or args.episodes_out) and args.map is None:
        raise UsageError("--scen, --episodes-out: only with --map")
    check_agent_radius_map(args)
    if args.scen_any_map and args.scen is None:
        raise UsageError("--scen-any-map: only with --scen")
    if args.diagonal is None:
        args.diagonal = "no-corner-cut" if args.scen is not None else "free"
        if args.scen is not None:
            print("gridnav: note: --scen: the diagonal rule is no-corner-cut, the benchmarks' (give --diagonal to change it)",
                  file=sys.stderr)
    register_backends()
    policy = load_policy(args.policy, args.seed, args.features)
    if getattr(policy, "continuous", False):
        if backend_spec(args.backend).drive is None:
            raise UsageError(f"--backend: {args.backend} takes the 8 moves, but {args.policy!r} is a velocity-command "
                             "policy: give a backend that drives one (physics)")
        if args.map is not None:
            raise UsageError(f"--map: a velocity-command policy ({args.policy!r}) runs on random worlds only")
    if args.map is not None:
        return _evaluate_on_map(args, policy)
    config = EvalConfig(backend=args.backend, diagonal=args.diagonal, on_collision=args.on_collision,
                        loop_window=args.loop_window, rays=policy_rays(policy, args.rays),
                        options=_trained_physics(policy) if args.backend == "physics" else None)
    world = WorldConfig(wall_count=args.walls, diagonal=config.expert_rule)
    progress = Progress("evaluate", "episode")
    try:
        with executor_from_args(args) as executor:
            summary, _ = evaluate(policy, world, args.worlds, args.seed, config, progress=progress,
                                  keep_episodes=False, executor=executor)
    finally:
        progress.close()
    label = f"{policy.name} ({args.backend})"
    text = results_tables({label: summary}) + "\n\n" + loop_rule(summary.get("loop_window", 0))
    print(text)
    if args.out:
        write_text_atomic(args.out, evaluation_report(text, args.worlds, args.walls, args.seed))
    if args.json:
        record = {"policy": args.policy, "backend": args.backend, "walls": args.walls, "seed": args.seed, **summary}
        write_text_atomic(args.json, json.dumps(record, indent=2))
    return 0



def _evaluate_on_map(args, policy) -> int:
    """``evaluate --map M``: ``--worlds`` episodes between starts and goals drawn on the map
    (world i from the evaluation stream ``eval_rng(seed, i)``), or with ``--scen S`` one episode
    per scenario and the count of those whose optimal length here differs from the file's by
    more than the scenario's tolerance; ``--episodes-out``: one row per episode, written as the
    chunks of :func:`gridnav.mapeval.evaluate_map` finish."""
    import json
    from contextlib import nullcontext

    from ..evaluate import EvalConfig
    from ..files import write_text_atomic
    from ..mapeval import episode_rows_file, evaluate_map

    gmap = read_map(args.map)
    options, radius, inflation = _map_agent(args, gmap, policy, always=True)
    config = EvalConfig(backend=args.backend, diagonal=args.diagonal, on_collision=args.on_collision,
                        loop_window=args.loop_window, rays=policy_rays(policy, args.rays), options=options,
                        trace=False)  # summaries and per-episode rows only
    scens = None if args.scen is None else _map_scenarios(args, gmap)
    progress = Progress("evaluate", "episode")
    t0 = time.perf_counter()
    try:
        with executor_from_args(args) as executor, \
                (episode_rows_file(args.episodes_out) if args.episodes_out else nullcontext()) as rows:
            result = evaluate_map(policy, gmap, config, worlds=None if scens else args.worlds, scenarios=scens,
                                  seed=args.seed, executor=executor, progress=progress, rows=rows,
                                  agent_radius=inflation)
    finally:
        progress.close()
    wall = time.perf_counter() - t0
    summary = {**result.summary, **({} if result.reference is None else result.reference.record())}
    text = _map_report(args, policy, gmap, (radius, inflation), summary, result, wall)
    if args.out:
        write_text_atomic(args.out, text + "\n")
    if args.json:
        record = {"policy": args.policy, "map": str(args.map), "scen": None if scens is None else str(args.scen),
                  "backend": args.backend, "diagonal": config.expert_rule, "wall_seconds": wall,
                  "chunk_worlds": result.chunk,
                  **({"agent_radius": options.agent_radius} if options is not None else {}),
                  **({"agent_radius": radius, "inflation_radius": inflation, "unreachable_inflated": result.unreachable}
                     if radius else {}),
                  "seed": args.seed, **summary}
        write_text_atomic(args.json, json.dumps(record, indent=2))
    return 0


def _map_scenarios(args, gmap) -> list:
    """The scenarios of ``--scen``, refused in one line when there are none, or when they name
    another map than ``--map``'s file (unless ``--scen-any-map``); :func:`gridnav.mapeval.evaluate_map`
    checks their size against the map's."""
    from ..maps import scenario_map_mismatch

    scens = read_scenarios(args.scen)
    if not scens:
        raise UsageError(f"--scen: {str(args.scen)!r} holds no scenario")
    other = None if args.scen_any_map else scenario_map_mismatch(scens, args.map)
    if other is not None:
        raise UsageError(f"--scen: {other} (--map's file); --scen-any-map runs them on it anyway")
    return scens


def _map_report(args, policy, gmap, radius, summary, result, wall) -> str:
    """Print the tables and the closing lines of ``evaluate --map`` (``radius``: the agent's and the
    map's inflation, cells); returns the tables' text (``--out``)."""
    label = f"{policy.name} ({args.backend}) on {args.map.name}"
    text = results_tables({label: summary}) + "\n\n" + loop_rule(summary.get("loop_window", 0))
    print(text)
    agent = f", agent radius {radius[0]:g} cells, the map inflated by {radius[1]:g}" if radius[0] else ""
    print(f"{summary['episodes']} episodes on {gmap.width} x {gmap.height} cells ({args.backend}{agent}) in "
          f"{wall:.2f} s ({summary['episodes'] / max(wall, 1e-9):.1f} a second, {result.chunk} at a time)")
    ref = result.reference
    if ref is not None:
        tol = f"{ref.tolerance_min:g}"
        tol += "" if ref.tolerance_max == ref.tolerance_min else f" to {ref.tolerance_max:g}"
        print(f"{ref.scenarios} scenarios; optimal length differs from the file's by more than its tolerance "
              f"({tol}) in {ref.mismatches}; largest difference {ref.max_difference:.2g}")
    if result.unreachable:
        print(f"{result.unreachable} scenarios not run: their start or goal is blocked or cut off once the map is "
              f"inflated by the agent's radius")
    return text


def add_agent_radius_flag(p) -> None:
    """``--agent-radius-m R`` (evaluate, record, video): the agent's radius in metres."""
    p.add_argument("--agent-radius-m", type=number_in(0.0, 1e6, lo_open=True), metavar="R",
                   help="with --map of a ROS map: the agent's radius in metres, R / resolution cells, above the "
                        "physics collision slop (0.03 cells) and at most 64 cells; the map is inflated by it (a "
                        "cell within R of an obstacle is blocked for the centre), the physics disc meets the raw map")


def check_agent_radius_map(args) -> None:
    """``--agent-radius-m`` is refused in one line without ``--map``."""
    if args.agent_radius_m is not None and args.map is None:
        raise UsageError("--agent-radius-m: only with --map")


def _map_agent(args, gmap, policy, always: bool = False):
    """(physics options, agent radius, inflation radius) of a command on ``gmap``: with
    ``--backend physics`` the policy's own PhysicsConfig (:func:`_trained_physics`, else the
    defaults; without ``--agent-radius-m``, None unless ``always``) with the disc of that radius;
    the radius in cells (:func:`_agent_radius`, 0: a point) and what the map is inflated by: the
    radius, and for the physics disc its settle tolerance too (it comes to rest up to that far off
    a cell centre)."""
    from dataclasses import replace

    options = None
    if args.backend == "physics" and (always or args.agent_radius_m is not None):
        from physics import PhysicsConfig

        options = _trained_physics(policy) or PhysicsConfig()
    radius = _agent_radius(args, gmap, 0.0 if options is None else options.slop)
    if not radius:
        return options, 0.0, 0.0
    if options is None:
        return None, radius, radius
    return replace(options, agent_radius=radius), radius, radius + options.settle_tolerance


def _agent_radius(args, gmap, slop: float) -> float:
    """``--agent-radius-m R`` in cells (R / the map's resolution; 0 when not given): UsageError
    when the map has no resolution (only a ROS map's YAML gives one) or the radius is not above
    the collision ``slop`` or over gridnav.inflation.MAX_RADIUS cells."""
    from ..inflation import MAX_RADIUS

    if args.agent_radius_m is None:
        return 0.0
    if gmap.resolution is None:
        raise UsageError(f"--agent-radius-m: {str(args.map)!r} is a {gmap.source} map without a resolution "
                         "(only a ROS map's YAML gives metres per cell)")
    r, res = args.agent_radius_m / gmap.resolution, gmap.resolution
    if not slop < r <= MAX_RADIUS:
        raise UsageError(f"--agent-radius-m: {args.agent_radius_m:g} m is {r:g} cells at {res:g} m per cell; the "
                         f"radius must lie in ({slop:g}, {MAX_RADIUS:g}] cells (above the collision slop), i.e. "
                         f"({slop * res:g}, {MAX_RADIUS * res:g}] m on this map")
    return r


def _trained_physics(policy):
    """The physics.PhysicsConfig a policy was trained in (an RL policy of a physics env with
    non-default ``physics`` settings), so the evaluation drives the same body; None: the defaults."""
    settings = getattr(policy, "env_extras", {}).get("physics")
    if settings is None:
        return None
    from physics import PhysicsConfig

    return settings if isinstance(settings, PhysicsConfig) else PhysicsConfig(**settings)


def _rollout_flags(p, episodes: int, most: int = 10**5):
    p.add_argument("--policy", default="expert", help="expert (default), random, or a model directory")
    p.add_argument("--backend", default="grid", help="grid (default) or physics")
    p.add_argument("--episodes", type=int_in(1, most), default=episodes)
    p.add_argument("--seed", type=seed, default=0, help="evaluation worlds' seed (and the random policy's)")
    p.add_argument("--walls", type=walls, default=0)
    p.add_argument("--diagonal", default="free", help="grid rule: free (default) or no-corner-cut")
    p.add_argument("--map", type=Path, help="a map file (MovingAI .map, ROS .yaml, .png/.pgm, ASCII): the "
                   "episodes' starts and goals are drawn on it by --seed (not with --walls)")
    add_agent_radius_flag(p)


def _policy_input(args) -> list:
    """The policy flag and the map as input paths of the command (a model folder, a map file)."""
    return ([] if args.policy in ("expert", "random") else [args.policy]) + ([args.map] if args.map else [])


def _rollout_map(args):
    """The ``--map`` of ``record``/``video`` as a :class:`gridnav.maps.GridMap` (None without
    one), read before any work: a bad file is one MapError line."""
    check_agent_radius_map(args)
    if args.map is None:
        return None
    if args.walls:
        raise UsageError("--walls: the worlds of --map are the map's own; give one or the other")
    return read_map(args.map)


def _map_setup(args, gmap, policy):
    """(EvalConfig, world of episode i) of ``record``/``video`` on ``gmap``: episode i's start and
    goal drawn by ``eval_rng(seed, i)`` as ``evaluate --map`` draws them
    (:class:`gridnav.mapeval.MapWorlds`); with ``--agent-radius-m`` on the map inflated as
    evaluate inflates it (:func:`_map_agent`), the worlds :class:`gridnav.inflation.InflatedWorld`s
    and the physics disc of that radius."""
    from ..evaluate import EvalConfig
    from ..mapeval import MapWorlds

    options, _, inflation = _map_agent(args, gmap, policy)
    config = EvalConfig(backend=args.backend, diagonal=args.diagonal, rays=policy_rays(policy, None),  # viz draws 8
                        options=options)
    made = MapWorlds(gmap, config.expert_rule, inflation, drawn=True)
    pairs = made.draw(args.episodes, args.seed)
    return config, lambda i: made.world((int(pairs[i, 0]), int(pairs[i, 1])), (int(pairs[i, 2]), int(pairs[i, 3])))


def _on_map(gmap, args=None) -> str:
    """', on NAME (W x H)' for the summary line of a command run on a map (and the agent's
    radius in cells when ``args`` give one); '' without one."""
    if gmap is None:
        return ""
    r = "" if args is None or args.agent_radius_m is None else \
        f", agent radius {args.agent_radius_m / gmap.resolution:g} cells"
    return f", on {gmap.path.name} ({gmap.width} x {gmap.height}{r})"


def _rollouts(args, gmap=None):
    """(tracks, EvalConfig, policy name) of ``args.episodes`` fresh worlds (on ``gmap``, a
    GridMap, when given), with both ray sets."""
    from viz.scene import build_tracks

    from ..evaluate import EvalConfig, eval_worlds, run_episodes
    from ..world import WorldConfig

    register_backends()
    policy = load_policy(args.policy, args.seed)
    if gmap is None:
        config = EvalConfig(backend=args.backend, diagonal=args.diagonal, rays=policy_rays(policy, None))  # viz draws 8
        worlds = eval_worlds(WorldConfig(wall_count=args.walls, diagonal=config.expert_rule), args.episodes, args.seed)
    else:
        config, world_of = _map_setup(args, gmap, policy)
        worlds = [world_of(i) for i in range(args.episodes)]
    progress = Progress("episodes", "episode")
    try:
        episodes = run_episodes(policy, worlds, config, progress=progress, seed=args.seed)
    finally:
        progress.close()
    return build_tracks(episodes, config), config, policy.name


RECORD_CHUNK = 64
"""Episodes stepped together (and tracks built at once) while recording."""


def _track_stream(args, counts, gmap=None):
    """(tracks, policy name): tracks of ``args.episodes`` fresh worlds (on ``gmap``, a GridMap,
    when given), made lazily in lockstep chunks (episode i in world i of
    :func:`gridnav.evaluate.eval_rng`, as if stepped all together); ``counts`` tallies their
    outcomes as they are made."""
    from viz.scene import build_tracks

    from ..evaluate import EVAL_CHUNK_CELLS, EvalConfig, eval_chunk, eval_rng, run_episodes
    from ..world import WorldConfig, generate_world

    register_backends()
    policy = load_policy(args.policy, args.seed)
    if gmap is None:
        config = EvalConfig(backend=args.backend, diagonal=args.diagonal, rays=policy_rays(policy, None))  # viz draws 8
        wc = WorldConfig(wall_count=args.walls, diagonal=config.expert_rule)
        chunk = min(RECORD_CHUNK, eval_chunk(wc, args.episodes))
        world_of = lambda i: generate_world(wc, eval_rng(args.seed, i))  # noqa: E731
    else:
        config, world_of = _map_setup(args, gmap, policy)
        chunk = max(1, min(RECORD_CHUNK, args.episodes, EVAL_CHUNK_CELLS // (gmap.width * gmap.height)))

    def tracks():
        for lo in range(0, args.episodes, chunk):
            worlds = [world_of(i) for i in range(lo, min(lo + chunk, args.episodes))]
            for t in build_tracks(run_episodes(policy, worlds, config, seed=args.seed, first_index=lo), config):
                counts[t.episode.outcome] += 1
                yield t

    return tracks(), policy.name


def _n_episodes(tracks) -> str:
    n = tracks if isinstance(tracks, int) else len(tracks)
    return f"{n} episode" + ("" if n == 1 else "s")


def _outcomes(tracks) -> str:
    from collections import Counter

    counts = tracks if isinstance(tracks, Counter) else Counter(t.episode.outcome for t in tracks)
    return ", ".join(f"{n} {k}" for k, n in counts.most_common())


def parser_record(sub):
    p = sub.add_parser("record", help="log episodes with their sensor rays to a Rerun .rrd")
    _rollout_flags(p, 5)
    p.add_argument("--layout", default="tree", help="tree (default: one file, episodes/{i}/...) or files (one each)")
    p.add_argument("--out", required=True, type=out_file, help="the .rrd file (parent folders are created)")


QUIET_FOOTER = "warn,re_log_encoding::rrd::file_sink=error"
"""Rerun's log filter while recording (unless RUST_LOG is set): a file streamed without a
footer (see :data:`viz.record.FOOTER_EPISODES`) is a choice, not a warning for the terminal."""


def cmd_record(args) -> int:
    from collections import Counter

    os.environ.setdefault("RUST_LOG", QUIET_FOOTER)  # read when Rerun is first imported
    from viz.record import RecordConfig, record_episodes

    from ..evaluate import EvalConfig

    check_out_file(args.out, "--out", ".rrd", inputs=_policy_input(args))
    EvalConfig(backend=args.backend, diagonal=args.diagonal)  # bad values fail before any work
    rconfig = RecordConfig(layout=args.layout)
    gmap = _rollout_map(args)
    t0 = time.perf_counter()
    counts: Counter = Counter()
    tracks, name = _track_stream(args, counts, gmap)
    progress = Progress("record", "episode")
    try:
        files = record_episodes(tracks, args.out, rconfig, progress=progress, total=args.episodes)
    finally:
        progress.close()
    size = sum(f.stat().st_size for f in files)
    print(f"{_n_episodes(args.episodes)} ({name}, {args.backend}{_on_map(gmap, args)}): {_outcomes(counts)}; "
          f"{size / 1e6:.1f} MB in {time.perf_counter() - t0:.2f} s")
    for f in files:
        print(f"-> {f}   (open with: rerun {f})")
    return 0


def parser_video(sub):
    p = sub.add_parser("video", help="render episodes to an H.264 mp4 (top-down and/or 3D)")
    _rollout_flags(p, 2, 1000)
    p.add_argument("--view", default="both", help="topdown, 3d or both (default, side by side)")
    p.add_argument("--fps", type=number_in(1.0, 240.0), default=10.0, help="frames per second, in [1, 240] (default 10)")
    p.add_argument("--width", type=int_in(64, 8192), help="frame width (even; default 960 for both, else 640)")
    p.add_argument("--height", type=int_in(64, 8192), default=480, help="frame height (even; default 480)")
    p.add_argument("--frames-per-step", type=int_in(1, 120), default=1, help="frames per move (more: smoother motion)")
    p.add_argument("--rays", default="own", help="own (the backend's, default), grid, physics or both")
    p.add_argument("--out", required=True, type=out_file, help="the .mp4 file (parent folders are created)")


def cmd_video(args) -> int:
    from viz.video import VideoConfig, write_video

    from ..evaluate import EvalConfig

    check_out_file(args.out, "--out", ".mp4", inputs=_policy_input(args))
    EvalConfig(backend=args.backend, diagonal=args.diagonal)
    width = args.width if args.width is not None else (960 if args.view == "both" else 640)
    vconfig = VideoConfig(view=args.view, width=width, height=args.height, fps=args.fps,
                          frames_per_step=args.frames_per_step, rays=args.rays)
    gmap = _rollout_map(args)
    t0 = time.perf_counter()
    tracks, _, name = _rollouts(args, gmap)
    progress = Progress("video", "frame")
    try:
        info = write_video(tracks, args.out, vconfig, progress=progress)
    finally:
        progress.close()
    dt = time.perf_counter() - t0
    print(f"{_n_episodes(tracks)} ({name}, {args.backend}{_on_map(gmap, args)}): {_outcomes(tracks)}; {info.frames} frames "
          f"{info.width}x{info.height} at {info.fps:g} fps ({info.codec}) in {dt:.2f} s -> {info.path}")
    return 0

