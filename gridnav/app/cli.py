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

from ..errors import ConfigError, GridnavError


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
    from ..dataset import DatasetConfig, preset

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
    from ..dataset import write_dataset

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

    from ..expert import astar_with_cost
    from ..world import WorldConfig, generate_world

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

    from ..directions import NAMES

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
    from ..dataset import load_dataset

    print(describe_dataset(load_dataset(args.file)))
    return 0


# ----------------------------------------------------------------------------- demo

def _parser_demo(sub):
    p = sub.add_parser("demo", help="the main job: data, models, closed loop on grid and physics, fidelity, .rrd, mp4")
    p.add_argument("--preset", default="paper-3k", help="training data (default paper-3k)")
    p.add_argument("--runs", type=_positive_int, help="use only this many of the preset's runs")
    p.add_argument("--models", default="rf,mlp", help="comma-separated models to train (default rf,mlp)")
    p.add_argument("--worlds", type=_positive_int, default=300, help="evaluation worlds per backend")
    p.add_argument("--episodes", type=_positive_int, default=3, help="episodes in the recording and the video")
    p.add_argument("--seed", type=_int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/demo"))


def cmd_demo(args) -> int:
    """Every capability once, small enough for a few minutes: see the README's "The demo"."""
    import physics
    from ..experiments import fidelity
    from viz.record import RecordConfig, record_episodes
    from viz.scene import build_tracks
    from viz.video import VideoConfig, write_video

    from ..dagger import fit
    from ..dataset import load_dataset, rebuild_world, write_dataset
    from ..evaluate import EvalConfig, ExpertPolicy, ModelPolicy, eval_worlds, evaluate, run_episodes
    from ..expert import astar
    from ..files import write_text_atomic
    from ..models import check_model_name, make_model, save_model

    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out: {str(args.out)!r} exists and is not a folder")
    names = [check_model_name(m.strip()) for m in args.models.split(",") if m.strip()]
    t_start = time.perf_counter()
    base = dataset_config_from_args(args)
    out, files = args.out, []

    def stage(text):
        print(f"[{time.perf_counter() - t_start:6.1f} s] {text}", flush=True)

    # 1. data: the paper's rule for the grid, no-corner-cut labels for the physics world
    data = {}
    for rule in ("free", "no-corner-cut"):
        config = replace(base, world=replace(base.world, diagonal=rule))
        path, rows = write_dataset(config, out / f"{args.preset}-{rule}.parquet")
        data[rule] = load_dataset(path)
        files.append(path)
        stage(f"dataset {rule}: {config.runs} runs, {rows} rows -> {path}")
    print(describe_dataset(data["free"]))
    world = rebuild_world(base, 0)
    print("run 0 with the expert's path (S start, G goal, * path, # blocked; north up):")
    print(world.render(astar(world.occupancy, world.start, world.goal)))

    # 2. models, 3. closed loop: grid models on the grid, no-corner-cut models in physics
    results, policies = {}, {}
    for rule, backend in (("free", "grid"), ("no-corner-cut", "physics")):
        ev = EvalConfig(backend=backend, diagonal=rule)
        wc = replace(base.world, diagonal=ev.expert_rule)
        summary, _ = evaluate(ExpertPolicy(), wc, args.worlds, args.seed, ev)
        results[f"expert ({backend})"] = summary
        for name in names:
            t0 = time.perf_counter()
            model = fit(lambda: make_model(name, random_state=args.seed), "dist+dir", data[rule])
            fit_s = time.perf_counter() - t0
            mdir = save_model(model, out / "models" / f"{name}-{rule}", "dist+dir",
                              train_config={"dataset": replace(base, world=wc).to_dict()})
            files.append(mdir)
            policies[(name, backend)] = ModelPolicy(model, "dist+dir", name)
            summary, _ = evaluate(policies[(name, backend)], wc, args.worlds, args.seed, ev)
            results[f"{name} ({backend})"] = summary
            stage(f"{name} on {rule} labels: fitted in {fit_s:.1f} s; {backend}: success "
                  f"{summary['success_rate']:.3f}, SPL {summary['spl']:.3f}")

    # 4. grid vs physics sensors and moves
    fcfg = fidelity.FidelityConfig(seed=args.seed)
    fsum, fpaths = fidelity.fidelity_report(replace(base, runs=min(base.runs, 500)), out / "fidelity", fcfg,
                                           out / "fidelity" / "summary.json")
    files.append(out / "fidelity" / "report.md")
    stage(f"fidelity: axis agreement {fsum['axis_agreement']:.4f}, diagonal {fsum['diagonal_agreement']:.4f}, "
          f"expert completion in physics free {fsum['expert_completion']['free']:.4f} / "
          f"no-corner-cut {fsum['expert_completion']['no-corner-cut']:.4f}")

    # 5. a recording and a video of the first model driving in physics
    ev = EvalConfig(backend="physics", diagonal="no-corner-cut")
    worlds = eval_worlds(replace(base.world, diagonal="no-corner-cut"), args.episodes, args.seed + 1)
    policy = policies[(names[0], "physics")] if names else ExpertPolicy()
    tracks = build_tracks(run_episodes(policy, worlds, ev), ev)
    files += record_episodes(tracks, out / "demo.rrd", RecordConfig())
    info = write_video(tracks, out / "demo.mp4", VideoConfig(view="both", width=960, height=480))
    files.append(info.path)
    stage(f"recording and video of {len(tracks)} {policy.name} episodes in physics")

    table = metrics_table(results)
    print("\n" + table + "\n\n" + deviation_table(results))
    write_text_atomic(out / "results.md", f"# gridnav demo\n\n{table}\n\n{deviation_table(results)}\n")
    files.append(out / "results.md")
    print("\nfiles:")
    for f in files:
        print(f"  {f}")
    print(f"open the recording with: rerun {out / 'demo.rrd'}")
    stage("done")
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
    p.add_argument("--features", help="with a model: the feature set it must have been trained on")
    p.add_argument("--seed", type=_int, default=0)
    p.add_argument("--out", type=Path, help="markdown report")
    p.add_argument("--json", type=Path, help="metrics as JSON")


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


def _check_out_file(path: Path | None, flag: str) -> None:
    """Refuse, before any work, an output file path that is a folder or lies under a file."""
    if path is not None:
        from ..files import check_out_path

        check_out_path(path, flag=flag)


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
    from ..evaluate import DEVIATION_BUCKETS

    lines = ["| policy | " + " | ".join(f"dev {b}: success (n)" for b in DEVIATION_BUCKETS) + " |",
             "|" + " --- |" * (1 + len(DEVIATION_BUCKETS))]
    for label, m in rows.items():
        cells = [f"{m['by_deviation'][b]['success_rate']:.3f} ({m['by_deviation'][b]['episodes']})"
                 for b in DEVIATION_BUCKETS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cmd_evaluate(args) -> int:
    import json

    from ..evaluate import EvalConfig, evaluate
    from ..files import write_text_atomic
    from ..world import WorldConfig

    _check_out_file(args.out, "--out")
    _check_out_file(args.json, "--json")
    config = EvalConfig(backend=args.backend, diagonal=args.diagonal, on_collision=args.on_collision)
    world = WorldConfig(wall_count=args.walls, diagonal=config.expert_rule)
    policy = load_policy(args.policy, args.seed, args.features)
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


# ----------------------------------------------------------------------------- dagger

def _parser_dagger(sub):
    p = sub.add_parser("dagger", help="DAgger against behaviour cloning and full-coverage expert data")
    p.add_argument("--model", default="rf", help="rf, xgb, logreg, svm, nb, knn or mlp")
    p.add_argument("--features", default="dist+dir")
    p.add_argument("--iterations", type=_int, default=5)
    p.add_argument("--runs", type=_positive_int, default=3000, help="training worlds")
    p.add_argument("--walls", type=_int, default=0)
    p.add_argument("--backend", default="grid", help="grid (default) or physics (labels use no-corner-cut)")
    p.add_argument("--diagonal", default="free", help="grid rule: free (default) or no-corner-cut")
    p.add_argument("--eval-worlds", type=_positive_int, default=500)
    p.add_argument("--beta", type=_float, default=0.5, help="expert share of the mixture in iteration 1")
    p.add_argument("--decay", type=_float, default=0.5, help="beta's factor per iteration")
    p.add_argument("--full-coverage", action="store_true", help="also train on every free cell of the training worlds")
    p.add_argument("--seed", type=_int, default=0)
    p.add_argument("--out", type=Path, required=True, help="folder for each iteration's model, metrics and plot")


def _plot_dagger(rows: list[dict], full: dict | None, path: Path) -> None:
    from ..plots import new_figure, save_png

    fig = new_figure(6, 4, dpi=120)
    ax = fig.subplots()
    it = [r["iteration"] for r in rows]
    ax.plot(it, [r["success_rate"] for r in rows], "o-", label="DAgger (iteration 0 = behaviour cloning)")
    ax.fill_between(it, [r["success_rate_ci"][0] for r in rows], [r["success_rate_ci"][1] for r in rows], alpha=0.2)
    if full is not None:
        ax.axhline(full["success_rate"], color="C2", ls="--", label="full-coverage expert data")
    ax.set_xlabel("iteration")
    ax.set_ylabel("success rate (95% CI)")
    ax.set_xticks(it)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    save_png(fig, path)


def cmd_dagger(args) -> int:
    import json

    from ..dagger import DaggerConfig, dagger, fit, full_coverage_dataset
    from ..dataset import DatasetConfig
    from ..evaluate import EvalConfig, ModelPolicy, evaluate
    from ..features import check_feature_set
    from ..files import write_text_atomic
    from ..models import check_model_name, make_model, save_model
    from ..world import WorldConfig

    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out: {str(args.out)!r} exists and is not a folder")
    check_model_name(args.model)
    check_feature_set(args.features)
    ev = EvalConfig(backend=args.backend, diagonal=args.diagonal)
    train = DatasetConfig(runs=args.runs, world=WorldConfig(wall_count=args.walls, diagonal=ev.expert_rule),
                          seed=args.seed)
    config = DaggerConfig(train=train, iterations=args.iterations, beta=args.beta, decay=args.decay,
                          eval_worlds=args.eval_worlds, eval=ev, seed=args.seed)
    make = lambda: make_model(args.model, random_state=args.seed)  # noqa: E731
    rows: list[dict] = []
    t0 = time.perf_counter()

    def done(it):
        save_model(it.model, args.out / f"iteration_{it.iteration}", args.features,
                   train_config={"dagger": {"iteration": it.iteration, "beta": it.beta, "rows": it.rows},
                                 "dataset": train.to_dict()})
        rows.append({"iteration": it.iteration, "beta": it.beta, "rows": it.rows, **it.summary})
        print(f"iteration {it.iteration}  beta {it.beta:.3f}  rows {it.rows:>8}  success {it.summary['success_rate']:.3f}"
              f"  SPL {it.summary['spl']:.3f}  collisions {it.summary['collision_rate']:.3f}"
              f"  ({time.perf_counter() - t0:.0f} s)", flush=True)

    dagger(make, args.features, config, on_iteration=done)
    full = None
    if args.full_coverage:
        df = full_coverage_dataset(train)
        model = fit(make, args.features, df)
        full, _ = evaluate(ModelPolicy(model, args.features), train.world, args.eval_worlds, args.seed, ev)
        full["rows"] = len(df)
        save_model(model, args.out / "full_coverage", args.features, train_config={"dataset": train.to_dict(),
                                                                                   "full_coverage": True})
        print(f"full coverage  rows {len(df):>8}  success {full['success_rate']:.3f}  SPL {full['spl']:.3f}")
    result = {"model": args.model, "features": args.features, "backend": args.backend, "runs": args.runs,
              "walls": args.walls, "iterations": rows, "full_coverage": full}
    write_text_atomic(args.out / "metrics.json", json.dumps(result, indent=2))
    _plot_dagger(rows, full, args.out / "success.png")
    table = ["| iteration | beta | rows | success | SPL | collision |", "| --- | --- | --- | --- | --- | --- |"]
    table += [f"| {r['iteration']} | {r['beta']:.3f} | {r['rows']} | {r['success_rate']:.3f} | {r['spl']:.3f} | "
              f"{r['collision_rate']:.3f} |" for r in rows]
    if full:
        table.append(f"| full coverage | - | {full['rows']} | {full['success_rate']:.3f} | {full['spl']:.3f} | "
                     f"{full['collision_rate']:.3f} |")
    write_text_atomic(args.out / "report.md", f"# DAgger: {args.model}, {args.features}, {args.backend}\n\n"
                      + "\n".join(table) + "\n\n![success vs iteration](success.png)\n")
    print(f"-> {args.out}/ (metrics.json, report.md, success.png, iteration_*/)")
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

    from ..evaluate import EvalConfig, eval_worlds, run_episodes
    from ..world import WorldConfig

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

    from ..evaluate import EvalConfig
    from ..files import check_out_path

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

    from ..evaluate import EvalConfig
    from ..files import check_out_path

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
    from ..experiments import fidelity

    from ..dataset import load_dataset
    from ..world import GridWorld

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
    fcfg = fidelity.FidelityConfig(physics=pcfg, samples_per_move=args.samples_per_move,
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
        s, paths = fidelity.fidelity_report(source, args.out, fcfg, args.json, progress, label)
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


# ----------------------------------------------------------------------------- train, score

def _parse_params(items) -> dict:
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


def _check_model_out(path: Path) -> None:
    if path.exists() and not path.is_dir():
        raise UsageError(f"--out: {str(path)!r} is a file; give a folder for the model")
    if path.is_dir() and any(path.iterdir()) and not (path / "manifest.json").is_file():
        raise UsageError(f"--out: {str(path)!r} is not empty and holds no gridnav model; refusing to overwrite it")


def _parser_train(sub):
    p = sub.add_parser("train", help="train one classifier on a dataset, score it, save it")
    p.add_argument("--data", required=True, type=Path, help="a dataset file from `gridnav generate`")
    p.add_argument("--model", required=True, help="rf, xgb, logreg, svm, nb, knn or mlp")
    p.add_argument("--features", default="dist+dir", help="dist, dist+dir (default) or dist+dir-sincos")
    p.add_argument("--split", default="row", help="row (the paper's protocol, default) or world (by run_id)")
    p.add_argument("--seed", type=_int, default=42, help="split and model seed (default 42, the paper's)")
    p.add_argument("--test-size", type=_float, default=0.2)
    p.add_argument("--stratify", action="store_true", help="row split stratified by action (the paper's text)")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="model parameter, e.g. hidden_layers=[64,32]")
    p.add_argument("--jobs", type=_positive_int, help="threads for the models that use them (default 1; see gridnav.models.make_model)")
    p.add_argument("--out", required=True, type=Path, help="model folder (manifest.json + weights)")
    p.add_argument("--json", type=Path, help="write the scores as JSON here")


def cmd_train(args) -> int:
    import json

    from ..dataset import dataset_config, load_dataset
    from ..experiments.training import TrainConfig, train_and_score
    from ..files import write_text_atomic
    from ..models import save_model

    config = TrainConfig(model=args.model, features=args.features, split=args.split, seed=args.seed,
                         test_size=args.test_size, stratify=args.stratify, params=_parse_params(args.param))
    _check_model_out(args.out)
    _check_out_file(args.json, "--json")
    from ..models import make_model

    make_model(config.model, **{k: tuple(v) if k == "hidden_layers" else v for k, v in config.params.items()})
    df = load_dataset(args.data)
    print(f"training {config.model} on {len(df):,} rows of {args.data} ({config.features}, {config.split} split, "
          f"seed {config.seed})", file=sys.stderr)
    result = train_and_score(df, config, n_jobs=args.jobs)
    summary = result.summary()
    cfg = dataset_config(df)
    train_config = {**config.to_dict(), "data": str(args.data), "n_train": result.n_train, "n_test": result.n_test,
                    "dataset_config": cfg.to_dict() if cfg else None}
    scores = {k: summary[k] for k in ("accuracy", "optimal_move_accuracy", "fit_seconds", "n_train", "n_test")}
    path = save_model(result.model, args.out, config.features, train_config=train_config, model_name=config.model,
                      metrics=scores)
    print(f"{config.model} ({config.features}, {config.split} split): accuracy {result.accuracy:.4f}, any-optimal "
          f"{result.optimal_move_accuracy:.4f}; {result.n_train:,} train / {result.n_test:,} test rows; fit "
          f"{result.fit_seconds:.2f} s -> {path}")
    if args.json:
        write_text_atomic(args.json, json.dumps({**summary, "data": str(args.data), "out": str(path)}, indent=2) + "\n")
    return 0


def _parser_score(sub):
    p = sub.add_parser("score", help="score a saved model on every row of a dataset")
    p.add_argument("--model", required=True, type=Path, help="a model folder from `gridnav train`")
    p.add_argument("--data", required=True, type=Path)
    p.add_argument("--features", help="the feature set you expect the model to use (checked)")
    p.add_argument("--json", type=Path)


def cmd_score(args) -> int:
    import json

    import numpy as np

    from ..dataset import load_dataset
    from ..experiments.training import TRAIN_COLUMNS, check_columns, score_predictions
    from ..features import check_feature_set, feature_matrix
    from ..files import write_text_atomic
    from ..models import load_model, predict_model

    _check_out_file(args.json, "--json")
    if args.features is not None:
        check_feature_set(args.features)
    model = load_model(args.model)
    if args.features is not None:
        model.check_feature_set(args.features)
    df = load_dataset(args.data)
    check_columns(df, TRAIN_COLUMNS, "to score a model")
    pred = predict_model(model, feature_matrix(df, model.feature_set))
    s = score_predictions(np.asarray(df["action"]), pred, np.asarray(df["optimal_actions"]))
    print(f"{model.model_name} ({model.feature_set}) on {len(df):,} rows of {args.data}: accuracy "
          f"{s['accuracy']:.4f}, any-optimal {s['optimal_move_accuracy']:.4f}")
    if args.json:
        write_text_atomic(args.json, json.dumps({"model": str(args.model), "model_name": model.model_name,
                                                 "features": model.feature_set, "data": str(args.data),
                                                 "rows": len(df), **s}, indent=2) + "\n")
    return 0


# ----------------------------------------------------------------------------- reproduce, eda

def _parser_reproduce(sub):
    p = sub.add_parser("reproduce", help="the paper's Table 3 or Table 4: paper, ours, difference")
    p.add_argument("table", help="table3 or table4")
    p.add_argument("--out", type=Path, default=Path("reports"), help="report folder (default reports/)")
    p.add_argument("--data-dir", type=Path, default=Path("data"), help="dataset cache (default data/)")
    p.add_argument("--split", help="row (the paper's protocol, default), world (the honest table) or both; "
                                   "a later run merges into the same report")
    p.add_argument("--models", help="comma-separated subset of rf,xgb,logreg,svm,nb,knn,mlp (table3)")
    p.add_argument("--seed", type=_int, default=42)
    p.add_argument("--workers", type=_positive_int, help="worker processes (default: all cores)")
    p.add_argument("--runs", type=_positive_int, help="shrink every dataset to this many runs (a smoke test)")
    p.add_argument("--overfit-check", action="store_true",
                   help="table4: also train three nets 100 epochs without early stopping (~9 CPU minutes more)")


def cmd_reproduce(args) -> int:
    from ..experiments import reproduce as rp

    if args.table not in ("table3", "table4"):
        raise UsageError(f"reproduce: {args.table!r} is not table3 or table4")
    split = args.split or "row"
    if split not in ("row", "world", "both"):
        raise UsageError(f"--split: {split!r} is not row, world or both")
    splits = ("row", "world") if split == "both" else (split,)
    for flag, path in (("--out", args.out), ("--data-dir", args.data_dir)):
        if path.exists() and not path.is_dir():
            raise UsageError(f"{flag}: {str(path)!r} exists and is not a folder")
    if args.models and args.table == "table4":
        raise UsageError("--models: only with table3 (table4 is the MLP)")
    if args.overfit_check and args.table != "table4":
        raise UsageError("--overfit-check: only with table4")
    models = tuple(m.strip() for m in args.models.split(",")) if args.models else rp.MODEL_NAMES
    for m in models:
        rp.check_model_name(m)
    t0 = time.perf_counter()

    def progress(done, total, message):
        print(f"[{done:>2}/{total}] {time.perf_counter() - t0:6.0f} s  {message}", file=sys.stderr, flush=True)

    if args.table == "table3":
        result = rp.run_table3(args.data_dir, models, splits, args.seed, args.workers, sensitivity="row" in splits,
                               runs=args.runs, progress=progress)
        written = rp.write_table3(result, args.out)
    else:
        result = rp.run_table4(args.data_dir, splits, args.seed, args.workers, runs=args.runs,
                               overfit_check=args.overfit_check, progress=progress)
        written = rp.write_table4(result, args.out)
    print(written["paths"]["md"].read_text())
    print(f"{args.table}: {result['wall_seconds']:.0f} s -> " + ", ".join(str(p) for p in written["paths"].values()))
    return 0


def _parser_eda(sub):
    p = sub.add_parser("eda", help="the paper's Figures 1-4 and label-conflict analysis of a dataset")
    p.add_argument("--data", required=True, type=Path)
    p.add_argument("--out", type=Path, default=Path("reports/eda"), help="report folder (default reports/eda/)")


def cmd_eda(args) -> int:
    from ..dataset import load_dataset
    from ..experiments.eda import eda_report

    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out: {str(args.out)!r} exists and is not a folder")
    df = load_dataset(args.data)
    res = eda_report(df, args.out, label=str(args.data))
    q = res["numbers"]["conflicts"]["quartile"]
    print(f"{len(df):,} rows: conflicting binned patterns {q['sensors']['conflicting_share']:.1%} without goal "
          f"direction (paper 31.7%), {q['sensors+goal_direction']['conflicting_share']:.1%} with it (paper 8.8%)")
    print(f"-> {res['paths']['md']} (+ {len(res['paths']) - 1} more files)")
    return 0


# ----------------------------------------------------------------------------- main

COMMANDS = ("generate", "world", "info", "evaluate", "dagger", "demo", "record", "video", "fidelity", "train", "score", "reproduce", "eda")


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
