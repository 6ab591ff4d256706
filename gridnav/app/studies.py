"""The commands that run studies and write reports: ``fidelity`` (grid vs physics),
``reproduce`` (the paper's Tables 3 and 4) and ``eda`` (the paper's Figures 1-4)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .args import (
    Progress, UsageError, check_out_file, check_out_folder, dataset_config_from_args, int_in, number_in, out_file,
    runs, seed, workers,
)


_PHYSICS_FLAGS = {"agent_radius": "agent_radius", "speed": "max_speed", "dt": "dt", "substeps": "substeps",
                  "sensor_range": "sensor_range", "ray_radius": "ray_radius", "noise": "sensor_noise_std"}


def parser_fidelity(sub):
    p = sub.add_parser("fidelity", help="grid vs physics: sensor agreement, the expert in physics, label changes")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--preset", help="paper-3k, paper-10k or paper-10k-3walls (generated in memory)")
    src.add_argument("--data", type=Path, help="a Parquet dataset written by `gridnav generate`")
    src.add_argument("--map", type=Path, help="an ASCII map file (# blocked, . free, S start, G goal; north up)")
    p.add_argument("--runs", type=runs, help="with --preset: only this many runs")
    p.add_argument("--seed", type=seed, help="with --preset: the dataset seed; it also seeds sampling and noise")
    p.add_argument("--agent-radius", type=number_in(0.0, 0.5, True, True, "agent_radius"), help="cells (default 0.3)")
    p.add_argument("--speed", type=number_in(0.0, 100.0, lo_open=True, field="max_speed"), help="cells per simulated second (default 3)")
    p.add_argument("--dt", type=number_in(0.0, 10.0, lo_open=True, field="dt"), help="control period, simulated seconds (default 0.1)")
    p.add_argument("--substeps", type=int_in(1, 1000, "substeps"), help="pymunk steps per control period (default 2)")
    p.add_argument("--sensor-range", type=number_in(0.0, 10000.0, lo_open=True, field="sensor_range"), help="cells (default unlimited)")
    p.add_argument("--ray-radius", type=number_in(0.0, 0.5, hi_open=True, field="ray_radius"), help="sensor ray thickness, cells (default 0)")
    p.add_argument("--noise", type=number_in(0.0, 1000.0, field="sensor_noise_std"), help="sensor noise std, cells (default 0)")
    p.add_argument("--samples-per-move", type=int_in(0, 1000, "samples_per_move"), default=1, help="trajectory points per arrived move (default 1)")
    p.add_argument("--out", required=True, type=Path, help="report folder (created)")
    p.add_argument("--json", type=out_file, help="also write the summary JSON here")


def cmd_fidelity(args) -> int:
    import physics  # imported only by this command

    from ..experiments import fidelity

    from ..dataset import load_dataset
    from ..world import GridWorld

    check_out_folder(args.out, inputs=[args.data, args.map])
    check_out_file(args.json, "--json", ".json", inputs=[args.data, args.map])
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
        if not args.map.is_file() or args.map.stat().st_size > 10**7:
            raise UsageError(f"--map: {str(args.map)!r} is not a regular file of at most 10 MB")
        try:
            text = args.map.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise UsageError(f"--map: cannot read {str(args.map)!r} ({type(exc).__name__})") from None
        source, label = GridWorld.from_ascii(text), f"map {args.map}"
    elif args.data is not None:
        source, label = load_dataset(args.data), f"dataset {args.data}"
        if len(source) == 0:
            raise UsageError(f"--data: {str(args.data)!r} has no rows; the report needs at least one run")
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



def parser_reproduce(sub):
    p = sub.add_parser("reproduce", help="the paper's Table 3 or Table 4: paper, ours, difference")
    p.add_argument("table", help="table3 or table4")
    p.add_argument("--out", type=Path, default=Path("reports"), help="report folder (default reports/)")
    p.add_argument("--data-dir", type=Path, default=Path("data"), help="dataset cache (default data/)")
    p.add_argument("--split", help="row (the paper's protocol, default), world (the honest table) or both; "
                                   "a later run merges into the same report")
    p.add_argument("--models", help="comma-separated subset of rf,xgb,logreg,svm,nb,knn,mlp (table3)")
    p.add_argument("--seed", type=int_in(0, 2**32 - 1), default=42)
    p.add_argument("--workers", type=workers, help="worker processes (default: all cores)")
    p.add_argument("--runs", type=runs, help="shrink every dataset to this many runs (a smoke test)")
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
        check_out_folder(path, flag)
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


def parser_eda(sub):
    p = sub.add_parser("eda", help="the paper's Figures 1-4 and label-conflict analysis of a dataset")
    p.add_argument("--data", required=True, type=Path)
    p.add_argument("--out", type=Path, default=Path("reports/eda"), help="report folder (default reports/eda/)")


def cmd_eda(args) -> int:
    from ..dataset import load_dataset
    from ..experiments.eda import eda_report

    check_out_folder(args.out, inputs=[args.data])
    df = load_dataset(args.data)
    if len(df) < 20 or "action" in df and df["action"].nunique() < 3:
        raise UsageError(f"--data: {str(args.data)!r} has {len(df)} rows; the analysis needs at least 20 rows "
                         "and 3 distinct actions (it fits an LDA on a held-out split)")
    res = eda_report(df, args.out, label=str(args.data))
    q = res["numbers"]["conflicts"]["quartile"]
    print(f"{len(df):,} rows: conflicting binned patterns {q['sensors']['conflicting_share']:.1%} without goal "
          f"direction (paper 31.7%), {q['sensors+goal_direction']['conflicting_share']:.1%} with it (paper 8.8%)")
    print(f"-> {res['paths']['md']} (+ {len(res['paths']) - 1} more files)")
    return 0

