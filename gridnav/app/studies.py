"""The commands that run studies and write reports: ``fidelity`` (grid vs physics),
``reproduce`` (the paper's Tables 3 and 4) and ``eda`` (the paper's Figures 1-4)."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from pathlib import Path

from ..validate import MIN_DT
from .args import (
    Progress, UsageError, add_ray_flag, check_out_file, check_out_folder, dataset_config_from_args,
    check_report_folder, executor_from_args, int_in, model_seed, number_in, out_file, runs, workers,
)
from .mapfiles import read_map


_PHYSICS_FLAGS = {  # argparse dest -> (physics.PhysicsConfig field, parser with the flag's range, help without the default)
    "agent_radius": ("agent_radius", number_in(0.0, 0.5, True, True, "agent_radius"), "agent radius, cells"),
    "mass": ("mass", number_in(0.0, 1e6, lo_open=True, field="mass"), "agent mass (its moment is a uniform disc's)"),
    "friction": ("friction", number_in(0.0, 100.0, field="friction"),
                 "Coulomb friction against obstacles (pymunk multiplies it by theirs, 1)"),
    "speed": ("max_speed", number_in(0.0, 100.0, lo_open=True, field="max_speed"),
              "top speed, cells per simulated second; at most slop*substeps/dt (one pymunk step's travel bounds "
              "an impact's overlap)"),
    "max_accel": ("max_accel", number_in(0.0, 1e6, lo_open=True, field="max_accel"),
                  "largest acceleration of the controller, cells/s^2"),
    "dt": ("dt", number_in(MIN_DT, 10.0, field="dt"), "control period, simulated seconds"),
    "substeps": ("substeps", int_in(1, 1000, "substeps"), "pymunk steps per control period"),
    "settle_tolerance": ("settle_tolerance", number_in(0.0, 0.5, lo_open=True, field="settle_tolerance"),
                         "a move arrives within this distance of the target centre, cells"),
    "sensor_range": ("sensor_range", number_in(0.0, 10000.0, lo_open=True, field="sensor_range"),
                     "longest sensor reading, cells (None: unlimited)"),
    "ray_radius": ("ray_radius", number_in(0.0, 0.5, hi_open=True, field="ray_radius"), "sensor ray thickness, cells"),
    "noise": ("sensor_noise_std", number_in(0.0, 1000.0, field="sensor_noise_std"), "sensor noise std, cells"),
    "speed_noise": ("speed_noise_std", number_in(0.0, 10.0, field="speed_noise_std"),
                    "actuation noise: relative speed std"),
    "heading_noise": ("heading_noise_std", number_in(0.0, 10.0, field="heading_noise_std"),
                      "actuation noise: heading std, radians"),
}


class _PhysicsDefault:
    """A PhysicsConfig field's default, read when the help is printed (so that building the
    parser does not import physics and pymunk)."""

    def __init__(self, name: str):
        self.name = name

    def __str__(self) -> str:
        import dataclasses

        from physics.config import PhysicsConfig

        return str({f.name: f.default for f in dataclasses.fields(PhysicsConfig)}[self.name])


@contextmanager
def _report_place(out: Path, replace_whole: bool):
    """Where a report is written: ``out`` itself (its own files replaced together), or with
    ``replace_whole`` a staging folder that replaces ``out`` whole at the end."""
    if not replace_whole:
        yield out
        return
    from ..files import atomic_folder

    with atomic_folder(out) as stage:
        yield stage


def parser_fidelity(sub):
    p = sub.add_parser("fidelity", help="grid vs physics: sensor agreement, the expert in physics, label changes")
    src = p.add_mutually_exclusive_group()  # and --map: one of the three, or --data with --map
    src.add_argument("--preset", help="paper-3k, paper-10k or paper-10k-3walls (generated in memory)")
    src.add_argument("--data", type=Path, help="a Parquet dataset written by `gridnav generate`")
    p.add_argument("--map", type=Path, help="a map file: an ASCII map (# blocked, . free, S start, G goal; north up) "
                   "or any other map gridnav reads (MovingAI .map, ROS .yaml, .png/.pgm; an ASCII map without "
                   "S and G too), whose start and goal are drawn by --seed (connected under both rules); with "
                   "--data, the map a map dataset's runs lie on")
    p.add_argument("--runs", type=runs, help="with --preset: only this many runs")
    p.add_argument("--seed", type=model_seed, help="with --preset: the dataset seed; with --map: the start and goal's "
                   "draw (when the map has no S and G); it also seeds sampling, noise and the closed loop's models")
    for dest, (fname, kind, text) in _PHYSICS_FLAGS.items():
        action = p.add_argument("--" + dest.replace("_", "-"), type=kind, help=text + " (default %(physics_default)s)")
        action.physics_default = _PhysicsDefault(fname)
    p.add_argument("--closed-loop-worlds", type=int_in(0, 100_000, "closed_loop_worlds"), default=200,
                   help="closed loop of grid-trained policies on grid / physics / physics+noise: evaluation worlds "
                        "per setting (default 200; 0 skips it); physics+noise takes --noise, --speed-noise and "
                        "--heading-noise when given, else sensor 0.05 cells, speed 0.1, heading 0.05 rad")
    p.add_argument("--closed-loop-runs", type=runs, default=1000,
                   help="runs of the no-corner-cut training dataset of the closed loop (default 1000)")
    p.add_argument("--closed-loop-models", default="rf,mlp", help="models of the closed loop (default rf,mlp)")
    p.add_argument("--samples-per-move", type=int_in(0, 1000, "samples_per_move"), default=1,
                   help="trajectory points per arrived move (default 1)")
    p.add_argument("--out", required=True, type=Path, help="report folder (created)")
    p.add_argument("--force", action="store_true", help="replace an --out folder that holds other files")
    p.add_argument("--json", type=out_file, help="also write the summary JSON here")


def _fidelity_map(args):
    """The world of ``fidelity --map``: an ASCII map with an S or a G is read as before
    (:meth:`gridnav.GridWorld.from_ascii`: one of each); any other map (any
    :func:`gridnav.maps.load_map` format, an ASCII map without S and G too) gets a start and
    goal drawn by :func:`gridnav.maps.draw_world` from ``eval_rng(seed, 0)`` (``evaluate
    --map``'s first world), connected under no-corner-cut and so under both rules the report
    compares."""
    from ..evaluate import eval_rng
    from ..maps import draw_world
    from ..reading import read_text
    from ..world import GridWorld

    path = args.map
    if path.suffix.lower() not in (".map", ".yaml", ".yml", ".png", ".pgm"):  # an ASCII map (load_map's rule)
        text = read_text(path, "--map", UsageError, 10**7)
        if "S" in text or "G" in text:
            return GridWorld.from_ascii(text)
    return draw_world(read_map(path), eval_rng(args.seed if args.seed is not None else 0, 0), "no-corner-cut")


def cmd_fidelity(args) -> int:
    import physics  # imported only by this command

    from ..experiments import fidelity

    from ..dataset import dataset_config, load_dataset, with_map
    from ..experiments.fidelity_output import REPORT_FILES

    if (args.preset, args.data, args.map) == (None, None, None) or (args.preset is not None and args.map is not None):
        raise UsageError("one of --preset, --data (with --map for a map dataset) or --map is required")

    replace_whole = check_report_folder(args.out, REPORT_FILES, args.force, inputs=[args.data, args.map])
    if replace_whole and args.json is not None and args.out.resolve() in args.json.resolve().parents:
        raise UsageError(f"--json: {str(args.json)!r} lies inside --out, which --force replaces whole; write it elsewhere")
    check_out_file(args.json, "--json", ".json", inputs=[args.data, args.map])
    for flag, path in (("--out", args.out), ("--json", args.json.parent if args.json else None)):
        while path is not None and not path.exists() and path != path.parent:
            path = path.parent
        if path is not None and not path.is_dir():
            raise UsageError(f"{flag}: {str(path)!r} is a file, not a folder")
    if args.preset is None and args.runs is not None:
        raise UsageError("--runs: only with --preset")
    if args.preset is None and args.map is None and args.seed is not None:
        raise UsageError("--seed: only with --preset or --map")
    kw = {f: getattr(args, a) for a, (f, _, _) in _PHYSICS_FLAGS.items() if getattr(args, a) is not None}
    pcfg = physics.PhysicsConfig(**kw)
    if args.closed_loop_worlds < 0:
        raise UsageError(f"--closed-loop-worlds: {args.closed_loop_worlds} is not >= 0")
    loop = None
    if args.closed_loop_worlds:
        models = tuple(m.strip() for m in args.closed_loop_models.split(",") if m.strip())
        noise = {f: getattr(args, a) for a, f in (("noise", "sensor_noise_std"), ("speed_noise", "speed_noise_std"),
                                                  ("heading_noise", "heading_noise_std")) if getattr(args, a) is not None}
        loop = fidelity.ClosedLoopConfig(models=models, train_runs=args.closed_loop_runs,
                                         worlds=args.closed_loop_worlds, **noise)
    fcfg = fidelity.FidelityConfig(physics=pcfg, samples_per_move=args.samples_per_move,
                                  seed=args.seed if args.seed is not None else 0, closed_loop=loop)
    if args.data is not None:
        source, label = load_dataset(args.data), f"dataset {args.data}"
        if len(source) == 0:
            raise UsageError(f"--data: {str(args.data)!r} has no rows; the report needs at least one run")
        if args.map is not None or (dataset_config(source) is not None and dataset_config(source).map is not None):
            source = (source, with_map(dataset_config(source), None if args.map is None else read_map(args.map)))
    elif args.map is not None:
        source, label = _fidelity_map(args), f"map {args.map}"
    else:
        config = dataset_config_from_args(args)
        source, label = config, f"preset {args.preset} ({config.runs} runs, seed {config.seed})"
    progress = Progress("fidelity")
    t0 = time.perf_counter()
    try:
        with _report_place(args.out, replace_whole) as where:
            s, paths = fidelity.fidelity_report(source, where, fcfg, args.json, progress, label)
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
    for policy, row in ((s.get("closed_loop") or {}).get("policies") or {}).items():
        print(f"closed loop {policy}: success " + ", ".join(f"{k} {pct(v['success_rate'])}" for k, v in row.items()))
    print(f"-> {args.out / 'report.md'} (+ {len(paths) - 1} more files)")
    return 0



def parser_reproduce(sub):
    p = sub.add_parser("reproduce", help="the paper's Table 3 or Table 4: paper, ours, difference")
    p.add_argument("table", help="table3 or table4")
    p.add_argument("--out", type=Path, default=Path("reports"),
                   help="report folder (default reports/): only the tables' files, other reports' folders beside them")
    p.add_argument("--force", action="store_true", help="replace an --out folder that holds other files")
    p.add_argument("--data-dir", type=Path, default=Path("data"), help="dataset cache (default data/)")
    p.add_argument("--split", help="row (the paper's protocol, default), world (the honest table) or both; "
                                   "a later run merges into the same report")
    p.add_argument("--models", help="comma-separated subset of rf,xgb,logreg,svm,nb,knn,mlp (table3)")
    p.add_argument("--seed", type=model_seed, default=42)
    p.add_argument("--workers", type=workers, help="worker processes (default: all cores)")
    p.add_argument("--runs", type=runs, help="shrink every dataset to this many runs (a smoke test)")
    p.add_argument("--overfit-check", action="store_true",
                   help="table4: also train three nets 100 epochs without early stopping (~9 CPU minutes more)")
    add_ray_flag(p)


def cmd_reproduce(args) -> int:
    from ..experiments import reproduce as rp

    if args.table not in ("table3", "table4"):
        raise UsageError(f"reproduce: {args.table!r} is not table3 or table4")
    split = args.split or "row"
    if split not in ("row", "world", "both"):
        raise UsageError(f"--split: {split!r} is not row, world or both")
    splits = ("row", "world") if split == "both" else (split,)
    replace_whole = check_report_folder(args.out, rp.REPORT_FILES, args.force, inputs=[args.data_dir], subfolders=True)
    check_out_folder(args.data_dir, "--data-dir")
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

    with executor_from_args(args) as executor:
        if args.table == "table3":
            result = rp.run_table3(args.data_dir, models, splits, args.seed, args.workers, sensitivity="row" in splits,
                                   runs=args.runs, progress=progress, executor=executor)
        else:
            result = rp.run_table4(args.data_dir, splits, args.seed, args.workers, runs=args.runs,
                                   overfit_check=args.overfit_check, progress=progress, executor=executor)
    with _report_place(args.out, replace_whole) as where:
        written = (rp.write_table3 if args.table == "table3" else rp.write_table4)(result, where)
    paths = [args.out / p.name for p in written["paths"].values()]
    print((args.out / written["paths"]["md"].name).read_text())
    print(f"{args.table}: {result['wall_seconds']:.0f} s -> " + ", ".join(str(p) for p in paths))
    return 0


def parser_eda(sub):
    p = sub.add_parser("eda", help="the paper's Figures 1-4 and label-conflict analysis of a dataset")
    p.add_argument("--data", required=True, type=Path)
    p.add_argument("--out", type=Path, default=Path("reports/eda"), help="report folder (default reports/eda/)")
    p.add_argument("--force", action="store_true", help="replace an --out folder that holds other files")


def cmd_eda(args) -> int:
    from ..dataset import load_dataset
    from ..experiments.eda import EDA_FILES, eda_report

    replace_whole = check_report_folder(args.out, EDA_FILES, args.force, inputs=[args.data])
    df = load_dataset(args.data)
    if len(df) < 20 or "action" in df and df["action"].nunique() < 3:
        raise UsageError(f"--data: {str(args.data)!r} has {len(df)} rows; the analysis needs at least 20 rows "
                         "and 3 distinct actions (it fits an LDA on a held-out split)")
    with _report_place(args.out, replace_whole) as where:
        res = eda_report(df, where, label=str(args.data))
    q = res["numbers"]["conflicts"]["quartile"]
    print(f"{len(df):,} rows: conflicting binned patterns {q['sensors']['conflicting_share']:.1%} without goal "
          f"direction (paper 31.7%), {q['sensors+goal_direction']['conflicting_share']:.1%} with it (paper 8.8%)")
    print(f"-> {args.out / res['paths']['md'].name} (+ {len(res['paths']) - 1} more files)")
    return 0

