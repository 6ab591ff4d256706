"""The commands that fit and score models: ``train`` (one classifier on a dataset), ``score``
(a saved model on a dataset) and ``dagger`` (DAgger against behaviour cloning)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .args import (
    UsageError, add_ray_flag, add_rays_flag, check_model_out, check_out_file, check_run_folder, executor_from_args, int_in,
    model_params, model_seed, number_in, out_file, register_backends, runs, trainable_split, walls, workers,
    worlds,
)
from .mapfiles import read_map
from .reports import dagger_report, write_dagger_report


def parser_train(sub):
    p = sub.add_parser("train", help="train one classifier on a dataset, score it, save it")
    p.add_argument("--data", required=True, type=Path, help="a dataset file from `gridnav generate`, or minari:NAME, "
                   "a Minari dataset of gridnav/GridNav-v0 (from `gridnav minari`; found as Minari finds it, under "
                   "$MINARI_DATASETS_PATH, else ~/.minari/datasets)")
    p.add_argument("--model", required=True, help="rf, xgb, logreg, svm, nb, knn or mlp")
    p.add_argument("--features", default="dist+dir", help="dist, dist+dir (default) or dist+dir-sincos")
    p.add_argument("--split", default="row", help="row (the paper's protocol, default) or world (by run_id)")
    p.add_argument("--seed", type=model_seed, default=42, help="split and model seed (default 42, the paper's)")
    p.add_argument("--test-size", type=number_in(0.0, 1.0, True, True), default=0.2)
    p.add_argument("--stratify", action="store_true", help="row split stratified by action (the paper's text)")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="model parameter, e.g. hidden_layers=[64,32]")
    p.add_argument("--jobs", type=workers, help="threads for the models that use them (default 1; see gridnav.models.make_model)")
    p.add_argument("--out", required=True, type=Path, help="model folder (manifest.json + weights)")
    p.add_argument("--json", type=out_file, help="write the scores as JSON here")


def cmd_train(args) -> int:
    import json

    from ..dataset import dataset_config
    from ..experiments.training import TrainConfig, train_and_score
    from ..files import write_text_atomic
    from ..models import save_model

    config = TrainConfig(model=args.model, features=args.features, split=args.split, seed=args.seed,
                         test_size=args.test_size, stratify=args.stratify, params=model_params(args.model, args.param))
    data = _data_input(args.data)
    check_model_out(args.out, inputs=[data])
    check_out_file(args.json, "--json", ".json", inputs=[data, args.out])
    df = _training_table(args.data)
    split = trainable_split(df, config, args.data)
    print(f"training {config.model} on {len(df):,} rows of {args.data} ({config.features}, {config.split} split, "
          f"seed {config.seed})", file=sys.stderr)
    result = train_and_score(df, config, n_jobs=args.jobs, split=split)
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


MINARI_PREFIX = "minari:"
"""``--data minari:NAME``: the Minari dataset NAME (:mod:`gridnav.minari_data`)."""


def _data_input(data: Path) -> Path:
    """The file or folder ``--data`` reads (a Minari dataset's folder for ``minari:NAME``), which
    no output may be, hold or lie inside."""
    if not str(data).startswith(MINARI_PREFIX):
        return data
    from ..minari_data import check_dataset_id, dataset_path

    return dataset_path(check_dataset_id(str(data)[len(MINARI_PREFIX):], "--data"))


def _training_table(data: Path):
    """The table ``--data`` names: a dataset file, or a Minari dataset's rows
    (:func:`gridnav.minari_data.to_table`)."""
    from ..dataset import load_dataset

    if not str(data).startswith(MINARI_PREFIX):
        return load_dataset(data)
    from ..minari_data import check_dataset_id, load, to_table

    name = check_dataset_id(str(data)[len(MINARI_PREFIX):], "--data")
    return to_table(load(name))


def parser_score(sub):
    p = sub.add_parser("score", help="score a saved model on every row of a dataset")
    p.add_argument("--model", required=True, type=Path, help="a model folder from `gridnav train`")
    p.add_argument("--data", required=True, type=Path)
    p.add_argument("--features", help="the feature set you expect the model to use (checked)")
    p.add_argument("--json", type=out_file)


def cmd_score(args) -> int:
    import json

    import numpy as np

    from ..dataset import load_dataset
    from ..experiments.training import TRAIN_COLUMNS, check_columns, score_predictions
    from ..features import check_feature_set, feature_matrix
    from ..files import write_text_atomic
    from ..models import load_model, predict_model

    check_out_file(args.json, "--json", ".json", inputs=[args.model, args.data])
    if args.features is not None:
        check_feature_set(args.features)
    model = load_model(args.model)
    if args.features is not None:
        model.check_feature_set(args.features)
    df = load_dataset(args.data)
    check_columns(df, TRAIN_COLUMNS, "to score a model")
    if len(df) == 0:
        raise UsageError(f"--data: {str(args.data)!r} has no rows; scoring needs at least 1")
    pred = predict_model(model, feature_matrix(df, model.feature_set))
    s = score_predictions(np.asarray(df["action"]), pred, np.asarray(df["optimal_actions"]))
    print(f"{model.model_name} ({model.feature_set}) on {len(df):,} rows of {args.data}: accuracy "
          f"{s['accuracy']:.4f}, any-optimal {s['optimal_move_accuracy']:.4f}")
    if args.json:
        write_text_atomic(args.json, json.dumps({"model": str(args.model), "model_name": model.model_name,
                                                 "features": model.feature_set, "data": str(args.data),
                                                 "rows": len(df), **s}, indent=2) + "\n")
    return 0



def parser_dagger(sub):
    p = sub.add_parser("dagger", help="DAgger against behaviour cloning and full-coverage expert data")
    p.add_argument("--model", default="rf", help="rf, xgb, logreg, svm, nb, knn, mlp, or gru (a recurrent memory policy)")
    p.add_argument("--features", default="dist+dir", help="dist+dir (default), dist, dist+dir-sincos, or egomap "
                   "(the robot's own 11x11 map, for a memory-as-a-map model); ignored by gru")
    p.add_argument("--expert", default="astar", help="label source: astar (the full-map A* expert, default) or "
                   "mapping (A* on the robot's own map: sees only what the robot saw)")
    p.add_argument("--epochs", type=int_in(1, 10_000, "epochs"), help="gru: epochs of behaviour cloning (default 12)")
    p.add_argument("--refit-epochs", type=int_in(1, 10_000, "refit_epochs"), default=4,
                   help="gru: epochs per DAgger iteration, warm-started from the last model (default 4)")
    p.add_argument("--iterations", type=int_in(0, 100), default=5)
    p.add_argument("--runs", type=runs, help="training worlds (default 3000; gru 2000, other memory learners 1000)")
    p.add_argument("--walls", type=walls, default=0)
    p.add_argument("--backend", default="grid", help="grid (default) or physics (labels use no-corner-cut)")
    p.add_argument("--diagonal", default="free", help="grid rule: free (default) or no-corner-cut")
    p.add_argument("--eval-worlds", type=worlds, default=500)
    p.add_argument("--beta", type=number_in(0.0, 1.0), default=0.5, help="expert share of the mixture in iteration 1")
    p.add_argument("--decay", type=number_in(0.0, 1.0), default=0.5, help="beta's factor per iteration")
    p.add_argument("--full-coverage", action="store_true", help="also train on every free cell of the training worlds")
    p.add_argument("--seed", type=model_seed, default=0)
    p.add_argument("--out", type=Path, required=True, help="folder for each iteration's model, metrics and plot "
                   "(new or empty; written whole when the run ends)")
    p.add_argument("--force", action="store_true", help="replace an --out folder that already holds files")
    add_rays_flag(p, "of the classifier's data and rollouts (default 8; the memory learners read the 8 lattice rays)")
    add_ray_flag(p)
    p.add_argument("--map", type=Path, help="a map file (MovingAI .map, ROS .yaml, .png/.pgm, ASCII): training and "
                   "evaluation worlds are start/goal pairs drawn on it (from disjoint streams), a quarter of its "
                   "shorter side apart; a classifier with --expert astar only")



def _dagger_learner(args, memory: bool):
    """The :class:`gridnav.dagger.Learner` the flags ask for."""
    from ..dagger import DatasetLearner
    from ..features import check_feature_set
    from ..models import check_model_name, make_model
    from ..policies.imitation import ClassifierLearner, GRULearner

    if args.model == "gru":
        from ..models.gru import GRUConfig

        gru = GRUConfig(seed=args.seed, **({"epochs": args.epochs} if args.epochs else {}))
        return GRULearner(gru, refit_epochs=args.refit_epochs, expert=args.expert)
    check_model_name(args.model)
    check_feature_set(args.features)
    make = lambda: make_model(args.model, random_state=args.seed)  # noqa: E731
    return ClassifierLearner(make, args.features, args.expert) if memory else DatasetLearner(make, args.features)


def cmd_dagger(args) -> int:
    from ..dagger import DaggerConfig
    from ..dataset import DatasetConfig
    from ..evaluate import EvalConfig
    from ..files import atomic_folder
    from ..models.registry import SEQUENCE_MODEL_NAMES
    from ..policies.imitation import make_expert
    from ..world import WorldConfig

    check_run_folder(args.out, args.force, inputs=[args.map] if args.map is not None else ())
    make_expert(args.expert)
    memory = args.model in SEQUENCE_MODEL_NAMES or args.features == "egomap" or args.expert != "astar"
    if args.runs is None:
        args.runs = (2000 if args.model == "gru" else 1000) if memory else 3000
    if memory:
        if args.rays not in (None, 8):
            raise UsageError(f"--rays: {args.rays}, but the memory learners (gru, egomap, --expert mapping) read "
                             "the 8 lattice rays; --rays is for a classifier with --expert astar")
        if getattr(args, "ray", None) is not None:
            raise UsageError("--ray: the memory learners (gru, egomap, --expert mapping) collect and train in this "
                             "process; drop --ray, or use a classifier with --expert astar")
        if args.full_coverage:
            raise UsageError("--full-coverage: only for a classifier on dist/dist+dir features with --expert astar")
    dmap = None
    if args.map is not None:
        if memory:
            raise UsageError("--map: DAgger on a map runs a classifier on dist/dist+dir features with --expert astar "
                             "(the gru, egomap and mapping learners do not run on a map)")
        if args.full_coverage:
            raise UsageError("--full-coverage: not with --map (every free cell of every training world of a map)")
        if args.walls:
            raise UsageError("--walls: not used with --map (the map is every world)")
        from ..dataset import DatasetMap
        from ..maps import MapSampler

        gmap = read_map(args.map)
        dmap = DatasetMap.of(gmap)
    learner = _dagger_learner(args, memory)
    register_backends()
    ev = EvalConfig(backend=args.backend, diagonal=args.diagonal, rays=args.rays or 8, trace=False)  # summaries only
    if dmap is not None:
        MapSampler(dmap.source, ev.expert_rule)  # a map without two connected free cells fails now
    train = DatasetConfig(runs=args.runs, world=WorldConfig(wall_count=args.walls, diagonal=ev.expert_rule),
                          seed=args.seed, rays=ev.rays, map=dmap)
    config = DaggerConfig(train=train, iterations=args.iterations, beta=args.beta, decay=args.decay,
                          eval_worlds=args.eval_worlds, eval=ev, seed=args.seed)
    with atomic_folder(args.out) as stage:  # nothing at --out until the whole run is written
        result, report = _run_dagger(args, learner, config, stage)
        write_dagger_report(stage, result, report)
    print(f"-> {args.out}/ (metrics.json, report.md, success.png, iteration_*/)")
    return 0


def _run_dagger(args, learner, config, out: Path) -> tuple[dict, str]:
    """Train and score every iteration into ``out`` (iteration_N/, full_coverage/); the
    metrics and the report's text."""
    from ..dagger import dagger, fit, full_coverage_dataset
    from ..evaluate import evaluate
    from ..models import save_model

    train, ev = config.train, config.eval
    rows: list[dict] = []
    t0 = time.perf_counter()

    def done(it):
        folder = out / f"iteration_{it.iteration}"
        tc = {"dagger": {"iteration": it.iteration, "beta": it.beta, "rows": it.rows, "expert": args.expert},
              "dataset": train.to_dict()}
        if args.model == "gru":
            from ..models.gru import save_gru

            save_gru(it.model, folder, tc)
        else:
            save_model(it.model, folder, args.features, train_config=tc)
        rows.append({"iteration": it.iteration, "beta": it.beta, "rows": it.rows, "seconds": time.perf_counter() - t0,
                     **it.summary})
        print(f"iteration {it.iteration}  beta {it.beta:.3f}  rows {it.rows:>8}  success {it.summary['success_rate']:.3f}"
              f"  SPL {it.summary['spl']:.3f}  collisions {it.summary['collision_rate']:.3f}"
              f"  4+ {it.summary['by_deviation']['4+']['success_rate']:.3f}  ({time.perf_counter() - t0:.0f} s)", flush=True)

    full = None
    with executor_from_args(args) as executor:
        dagger(learner, config, on_iteration=done, executor=executor)
        if args.full_coverage:
            df = full_coverage_dataset(train)
            model = fit(learner.make_model, args.features, df)
            full, _ = evaluate(learner.policy(model), train.world, args.eval_worlds, args.seed, ev, executor=executor)
            full["rows"] = len(df)
    if full is not None:
        save_model(model, out / "full_coverage", args.features,
                   train_config={"dataset": train.to_dict(), "full_coverage": True})
        print(f"full coverage  rows {len(df):>8}  success {full['success_rate']:.3f}  SPL {full['spl']:.3f}")
    features = "gru" if args.model == "gru" else args.features
    result = {"model": args.model, "features": features, "expert": args.expert, "backend": args.backend,
              "runs": args.runs, "walls": args.walls, "iterations": rows, "full_coverage": full,
              **({"map": train.map.to_dict()} if train.map is not None else {})}
    return result, dagger_report(rows, full, args.model, features, args.backend)
