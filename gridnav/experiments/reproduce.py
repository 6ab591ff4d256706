"""The paper's Tables 3 and 4, reproduced under its protocol and scored honestly beside it.

``run_table3`` trains the seven models on the four dataset columns of Table 3 (the datasets are
the presets of :mod:`gridnav.dataset`, generated once into ``data_dir`` and reused), with the
paper's 80/20 unstratified row split (seed 42) and, for the honest table, the world split.
``run_table4`` trains the twelve MLP architectures of Table 4 on the 3-wall 10k set. Both return
plain dicts (JSON-able) that ``write_table3`` / ``write_table4`` turn into markdown, CSV, JSON
and a grouped bar chart; nothing here prints (progress goes to an optional callback).

Jobs run in ``workers`` spawned processes, each model single-threaded (one process per core
uses the cores better than threads inside one model: libsvm and the small torch MLPs are serial,
and every fit is deterministic, so the results do not depend on ``workers``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from .. import __version__
from ..errors import ConfigError
from ..models import MODEL_NAMES, PAPER_NAMES, SCALED, check_model_name, default_n_jobs
from ..plots import new_figure, save_png

ProgressFn = Callable[[int, int, str], None]


@dataclass(frozen=True)
class Column:
    """One column of Table 3: a dataset preset under a feature set."""

    label: str
    preset: str
    features: str


TABLE3_COLUMNS: tuple[Column, ...] = (
    Column("Dist_3k", "paper-3k", "dist"),
    Column("Dist+Dir_3k", "paper-3k", "dist+dir"),
    Column("Dist+Dir_10k", "paper-10k", "dist+dir"),
    Column("Dist+Dir+3W_10k", "paper-10k-3walls", "dist+dir"),
)

PAPER_TABLE3: dict[str, tuple[float, float, float, float]] = {
    "rf": (0.379, 0.891, 0.889, 0.848),
    "xgb": (0.436, 0.885, 0.889, 0.849),
    "svm": (0.343, 0.844, 0.859, 0.812),
    "mlp": (0.347, 0.867, 0.881, 0.838),
    "logreg": (0.229, 0.602, 0.592, 0.548),
    "nb": (0.233, 0.787, 0.781, 0.679),
    "knn": (0.279, 0.588, 0.626, 0.622),
}
"""Table 3 of the paper: held-out accuracy per model and column."""

PAPER_ROWS: dict[str, int] = {"paper-3k": 35452, "paper-10k": 118211, "paper-10k-3walls": 118211}
"""Labelled rows per dataset as the paper's Table 2 states them (the 3-wall count repeats the
0-wall one)."""

PAPER_TABLE4: tuple[tuple[tuple[int, ...], float], ...] = (
    ((16, 32), 0.839), ((32, 16), 0.840), ((64, 32), 0.846), ((32, 64), 0.844),
    ((128, 64), 0.835), ((256, 128), 0.808),
    ((64, 32, 16), 0.842), ((16, 32, 64), 0.840), ((128, 64, 32), 0.828),
    ((256, 128, 64), 0.804), ((128, 128, 128), 0.800), ((256, 256, 256), 0.804),
)
"""Table 4 of the paper: MLP hidden layers and accuracy on Dist+Dir+3W_10k."""

TABLE4_COLUMN = Column("Dist+Dir+3W_10k", "paper-10k-3walls", "dist+dir")
TOLERANCE = 0.03
SEED = 42
_COST = {"svm": 0, "mlp": 1, "rf": 2, "xgb": 3, "logreg": 4, "knn": 5, "nb": 6}


# -- datasets ---------------------------------------------------------------------------------
def cached_dataset(preset_name: str, data_dir="data", runs: int | None = None):
    """The preset's dataset from ``data_dir/<preset>.parquet``, generated (and saved atomically)
    when missing or generated with another config. ``runs`` shrinks the preset (smoke tests;
    cached as ``<preset>-<runs>runs.parquet``). Returns (DataFrame, path)."""
    from dataclasses import replace

    from ..dataset import dataset_config, generate_dataset, load_dataset, preset, save_dataset
    from ..errors import DatasetError

    config = preset(preset_name)
    name = preset_name
    if runs is not None:
        config = replace(config, runs=runs)
        name = f"{preset_name}-{runs}runs"
    path = Path(data_dir) / f"{name}.parquet"
    if path.is_file():
        try:
            df = load_dataset(path)
            cached = dataset_config(df)
        except DatasetError:
            cached = None
        if cached is not None and cached.to_dict() | {"workers": 1} == config.to_dict() | {"workers": 1}:
            return df, path
    df = generate_dataset(config)
    save_dataset(df, path)
    return df, path


def tie_statistics(table) -> dict:
    """How often A*'s label is one of several optimal moves."""
    mask = np.asarray(table["optimal_actions"], dtype=np.int64)
    n_opt = sum(((mask >> i) & 1) for i in range(8))
    return {"rows": int(len(mask)), "runs": int(np.unique(np.asarray(table["run_id"])).size),
            "share_rows_with_ties": float(np.mean(n_opt > 1)), "mean_optimal_moves": float(np.mean(n_opt))}


# -- jobs -------------------------------------------------------------------------------------
def _init_worker():
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


@lru_cache(maxsize=4)
def _load(path: str):
    from ..dataset import load_dataset

    return load_dataset(path)


@lru_cache(maxsize=8)
def _split(path: str, split: str, seed: int):
    from .training import split_indices

    return split_indices(_load(path), split, 0.2, seed)


def _run_job(job: dict) -> dict:
    """One fit and score; ``job`` is a plain dict so it crosses process boundaries."""
    from .training import TrainConfig, train_and_score

    table = _load(job["data"])
    config = TrainConfig(model=job["model"], features=job["features"], split=job["split"], seed=job["seed"],
                         params=job.get("params", {}), scale=job.get("scale"))
    labels = job.get("labels")
    if labels == "goal-closest":
        from .training import goal_closest_labels

        table = table.copy()
        table["action"] = goal_closest_labels(table).astype(table["action"].dtype)
    result = train_and_score(table, config, n_jobs=job.get("n_jobs", 1),
                             split=_split(job["data"], job["split"], job.get("split_seed", job["seed"])))
    out = {k: job[k] for k in ("id", "model", "features", "split", "seed")}
    out.update({k: job[k] for k in ("column", "dataset", "params", "labels", "scale") if k in job})
    s = result.summary()
    out.update({k: s[k] for k in ("accuracy", "optimal_move_accuracy", "fit_seconds", "predict_seconds",
                                  "fit_cpu_seconds", "predict_cpu_seconds",
                                  "n_train", "n_test", "n_train_runs", "n_test_runs", "per_class",
                                  "confusion_matrix")})
    est = getattr(result.model, "steps", [[None, result.model]])[-1][1]
    if hasattr(est, "n_epochs_"):
        out["epochs"] = int(est.n_epochs_)
        out["best_epoch"] = int(est.best_epoch_)
    return out


def run_jobs(jobs: list[dict], workers: int | None = None, progress: ProgressFn | None = None) -> list[dict]:
    """Run ``jobs`` (dicts for :func:`_run_job`) in ``workers`` spawned processes (1: here,
    multi-threaded models); results in job order whatever the completion order."""
    workers = default_n_jobs() if workers is None else workers
    if workers < 1:
        raise ConfigError("workers", workers, "an integer >= 1")
    done, out = 0, {}

    def record(res):
        nonlocal done
        done += 1
        out[res["id"]] = res
        if progress is not None:
            tag = f"{res['model']} {res.get('column', res['features'])} {res['split']}"
            if res.get("params", {}).get("hidden_layers"):
                tag += " " + str(list(res["params"]["hidden_layers"]))
            progress(done, len(jobs), f"{tag}: accuracy {res['accuracy']:.3f}, any-optimal "
                                      f"{res['optimal_move_accuracy']:.3f} (fit {res['fit_seconds']:.1f} s)")

    if workers == 1 or len(jobs) == 1:
        for job in jobs:
            record(_run_job({**job, "n_jobs": 1}))
    else:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(min(workers, len(jobs)), initializer=_init_worker) as pool:
            for res in pool.imap_unordered(_run_job, [{**j, "n_jobs": 1} for j in jobs]):
                record(res)
    return [out[j["id"]] for j in jobs]


def _run_entry(what: str, results: list[dict], wall: float, workers: int, load0) -> dict:
    cpu = sum(r.get("fit_cpu_seconds", 0.0) + r.get("predict_cpu_seconds", 0.0) for r in results)
    return {"what": what, "jobs": len(results), "wall_seconds": round(wall, 1), "cpu_seconds": round(cpu, 1),
            "workers": workers, "cpus": default_n_jobs(), "load_average_at_start": load0,
            "load_average_at_end": _machine()["load_average_1_5_15"]}


def _log_of(result: dict) -> list[dict]:
    """The result's run log (results written before the log existed: rebuilt from their fields)."""
    if result.get("run_log"):
        return result["run_log"]
    entries = []
    for prev in result.get("previous_runs", []) + [result]:
        m = prev.get("machine") or {}
        entries.append({"what": f"table{result.get('table')} " + "+".join(prev.get("splits") or []),
                        "jobs": None, "wall_seconds": prev.get("wall_seconds") or float("nan"), "cpu_seconds": float("nan"),
                        "workers": prev.get("workers", result.get("workers")), "cpus": m.get("cpus"),
                        "load_average_at_start": m.get("load_average_at_start"),
                        "load_average_at_end": m.get("load_average_1_5_15")})
    return entries


def _runs_table(log: list[dict]) -> list[str]:
    L = ["| run | jobs | wall s | CPU s (fits + predictions) | workers / CPUs | load average at start -> end |",
         "| --- | --- | --- | --- | --- | --- |"]
    for e in log:
        L.append(f"| {e['what']} | {e['jobs'] if e['jobs'] is not None else 'n/a'} | {_fmt(e['wall_seconds'], 0)} | "
                 f"{_fmt(e['cpu_seconds'], 0)} | "
                 f"{e['workers']} / {e['cpus']} | {e['load_average_at_start']} -> {e['load_average_at_end']} |")
    return L


def _machine() -> dict:
    import platform

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {"cpus": default_n_jobs(), "platform": platform.platform(), "python": platform.python_version(),
            "load_average_1_5_15": [round(v, 2) for v in load]}


# -- Table 3 ----------------------------------------------------------------------------------
def run_table3(data_dir="data", models=MODEL_NAMES, splits=("row", "world"), seed: int = SEED,
               workers: int | None = None, sensitivity: bool = True, runs: int | None = None,
               progress: ProgressFn | None = None) -> dict:
    """Train and score every (model, column, split) of Table 3; returns a JSON-able dict.
    ``runs`` shrinks every dataset to that many runs (smoke tests; not comparable to the paper)."""
    for m in models:
        check_model_name(m)
    for s in splits:
        if s not in ("row", "world"):
            raise ConfigError("split", s, "row or world")
    t0 = time.perf_counter()
    load0 = _machine()["load_average_1_5_15"]
    paths, datasets = {}, {}
    for col in TABLE3_COLUMNS:
        if col.preset not in paths:
            df, path = cached_dataset(col.preset, data_dir, runs)
            paths[col.preset] = str(path)
            datasets[col.preset] = {**tie_statistics(df), "paper_rows": PAPER_ROWS[col.preset], "path": str(path)}
    jobs = []
    for split in splits:
        for ci, col in enumerate(TABLE3_COLUMNS):
            for m in models:
                jobs.append({"model": m, "features": col.features, "split": split, "seed": seed,
                             "column": col.label, "dataset": col.preset, "data": paths[col.preset],
                             "_cost": (_COST[m], -ci)})
    if sensitivity:  # every model once more on Dist+Dir_3k, labels re-chosen by another tie-break
        col = TABLE3_COLUMNS[1]
        for m in models:
            jobs.append({"model": m, "features": col.features, "split": "row", "seed": seed,
                         "column": col.label, "dataset": col.preset, "data": paths[col.preset],
                         "labels": "goal-closest", "_cost": (_COST[m], -1)})
        for m in (m for m in models if m in SCALED):  # the scaling choice, measured: raw features
            jobs.append({"model": m, "features": col.features, "split": "row", "seed": seed,
                         "column": col.label, "dataset": col.preset, "data": paths[col.preset],
                         "scale": False, "_cost": (_COST[m], -1)})
    for i, j in enumerate(jobs):
        j["id"] = i
    order = sorted(jobs, key=lambda j: j.pop("_cost"))
    results = run_jobs(order, workers, progress)
    records = [r for r in results if "labels" not in r and "scale" not in r]
    sens = [r for r in results if "labels" in r or "scale" in r]
    n_workers = default_n_jobs() if workers is None else workers
    what = "+".join(list(splits) + (["sensitivity"] if sensitivity else []))
    log = [_run_entry(f"table3 {what}", results, time.perf_counter() - t0, n_workers, load0)]
    return {"table": 3, "gridnav_version": __version__, "seed": seed, "splits": list(splits), "runs": runs,
            "models": list(models), "columns": [c.__dict__ for c in TABLE3_COLUMNS], "datasets": datasets,
            "records": sorted(records, key=lambda r: r["id"]), "label_sensitivity": sens, "run_log": log,
            "wall_seconds": time.perf_counter() - t0,
            "workers": default_n_jobs() if workers is None else workers,
            "machine": {**_machine(), "load_average_at_start": load0}}


def _fmt(v, digits=3):
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _signed(v):
    return "n/a" if v is None else f"{v:+.3f}"


def _lookup(records, model, column, split, key="accuracy"):
    for r in records:
        if r["model"] == model and r.get("column") == column and r["split"] == split:
            return r[key]
    return None


def merge_results(old: dict | None, new: dict) -> dict:
    """``new`` plus the records of ``old`` for splits/models ``new`` did not run (same seed)."""
    if not old or any(old.get(k) != new.get(k) for k in ("seed", "table", "runs")):
        return new
    keys = {(r["model"], r.get("column"), r["split"], json.dumps(r.get("params", {}), sort_keys=True))
            for r in new["records"]}
    kept = [r for r in old["records"]
            if (r["model"], r.get("column"), r["split"], json.dumps(r.get("params", {}), sort_keys=True)) not in keys]
    merged = dict(new)
    merged["records"] = kept + new["records"]
    merged["splits"] = sorted({r["split"] for r in merged["records"]}, key=["row", "world"].index)
    if not new.get("label_sensitivity") and old.get("label_sensitivity"):
        merged["label_sensitivity"] = old["label_sensitivity"]
    old_log = _log_of(old)
    merged["run_log"] = old_log + new.get("run_log", [])
    return merged


def table3_rows(result: dict) -> list[dict]:
    """Long-format rows: one per (model, column, split) with the paper's value and the difference."""
    rows = []
    for r in result["records"]:
        ci = [c["label"] for c in result["columns"]].index(r["column"])
        paper = PAPER_TABLE3[r["model"]][ci] if r["split"] == "row" else None
        rows.append({"model": r["model"], "model_name": PAPER_NAMES[r["model"]], "column": r["column"],
                     "dataset": r["dataset"], "features": r["features"], "split": r["split"],
                     "paper": paper, "ours": round(r["accuracy"], 4),
                     "difference": round(r["accuracy"] - paper, 4) if paper is not None else None,
                     "optimal_move_accuracy": round(r["optimal_move_accuracy"], 4),
                     "fit_seconds": round(r["fit_seconds"], 2), "predict_seconds": round(r["predict_seconds"], 2),
                     "fit_cpu_seconds": round(r.get("fit_cpu_seconds", float("nan")), 2),
                     "n_train": r["n_train"], "n_test": r["n_test"]})
    return rows


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def table3_markdown(result: dict) -> str:
    cols = [c["label"] for c in result["columns"]]
    recs = result["records"]
    models = [m for m in MODEL_NAMES if any(r["model"] == m for r in recs)]
    splits = result["splits"]
    L = ["# Table 3, reproduced", ""]
    L.append(f"gridnav {result['gridnav_version']}; datasets: the presets paper-3k, paper-10k, paper-10k-3walls "
             f"(dataset seed 0); split and model seed {result['seed']}. Regenerate with "
             "`gridnav reproduce table3 --out reports/`.")
    L.append("")
    if "row" in splits:
        L += ["## Under the paper's protocol", "",
              "80/20 row split, unstratified (as the paper's code; its text says stratified), strict accuracy "
              "(the prediction equals the move A* chose). Each cell: paper / ours / ours - paper; "
              f"**bold** where the difference exceeds ±{TOLERANCE}.", ""]
        L.append("| Model | " + " | ".join(cols) + " |")
        L.append("| --- |" + " --- |" * len(cols))
        outside = []
        n_cells = 0
        for m in models:
            cells = []
            for ci, c in enumerate(cols):
                ours = _lookup(recs, m, c, "row")
                paper = PAPER_TABLE3[m][ci]
                if ours is None:
                    cells.append(f"{paper:.3f} / n/a")
                    continue
                n_cells += 1
                d = ours - paper
                txt = f"{paper:.3f} / {ours:.3f} / {d:+.3f}"
                if abs(d) > TOLERANCE:
                    txt = f"**{txt}**"
                    outside.append((m, c, d))
                cells.append(txt)
            L.append(f"| {PAPER_NAMES[m]} | " + " | ".join(cells) + " |")
        L += ["", f"{n_cells - len(outside)} of {n_cells} cells within ±{TOLERANCE}."]
        if outside:
            L.append("Outside: " + ", ".join(f"{PAPER_NAMES[m]} {c} ({d:+.3f})" for m, c, d in outside) + ".")
        L.append("")
    if "world" in splits:
        L += ["## The honest table: world split", "",
              "80/20 split by run_id (no world on both sides). Strict accuracy, then any-optimal accuracy "
              "(the prediction is any optimal move at that cell). Each cell: row split / world split.", ""]
        for key, title in (("accuracy", "Strict accuracy"), ("optimal_move_accuracy", "Any-optimal accuracy")):
            L += [f"**{title}** (row / world)", "", "| Model | " + " | ".join(cols) + " |", "| --- |" + " --- |" * len(cols)]
            for m in models:
                cells = [f"{_fmt(_lookup(recs, m, c, 'row', key))} / {_fmt(_lookup(recs, m, c, 'world', key))}" for c in cols]
                L.append(f"| {PAPER_NAMES[m]} | " + " | ".join(cells) + " |")
            L.append("")
    elif "row" in splits:
        L += ["## Any-optimal accuracy (row split)", "",
              "The prediction is any optimal move at that cell (the `optimal_actions` bitmask).", "",
              "| Model | " + " | ".join(cols) + " |", "| --- |" + " --- |" * len(cols)]
        for m in models:
            L.append(f"| {PAPER_NAMES[m]} | " + " | ".join(_fmt(_lookup(recs, m, c, 'row', 'optimal_move_accuracy')) for c in cols) + " |")
        L.append("")
    L += ["## Measured explanations of the differences", ""]
    L += ["| Dataset | rows (ours) | rows (paper's Table 2) | runs | rows with several optimal moves | optimal moves per row |",
          "| --- | --- | --- | --- | --- | --- |"]
    for name, d in result["datasets"].items():
        L.append(f"| {name} | {d['rows']:,} | {d['paper_rows']:,} | {d['runs']:,} | {d['share_rows_with_ties']:.1%} | "
                 f"{d['mean_optimal_moves']:.2f} |")
    ds = result["datasets"]
    if result.get("runs") is None and {"paper-3k", "paper-10k", "paper-10k-3walls"} <= set(ds):
        rel = {k: ds[k]["rows"] / ds[k]["paper_rows"] - 1 for k in ("paper-3k", "paper-10k")}
        walls = ds["paper-10k-3walls"]["rows"] / ds["paper-10k"]["rows"] - 1
        L.append("")
        L.append(f"- The paper gives 118,211 rows for both 10k datasets: its 3-wall count repeats the 0-wall one. "
                 f"Walls lengthen paths: our 3-wall set has {walls:+.1%} rows over our 0-wall one. Our 3k and 10k "
                 f"sets differ from the paper's counts by {rel['paper-3k']:+.2%} and {rel['paper-10k']:+.2%}.")
    else:
        L += ["", f"- A shrunken run ({result.get('runs')} runs per dataset): not comparable to the paper's numbers."]
    L += [
          "- Strict accuracy scores one of several optimal moves as wrong. Where a cell has ties, which optimal "
          "move is the label is decided by the expert's tie-breaking, which this project's A* documents and the "
          "paper's differs from (its A* ran forward with a different heap order). The gap between any-optimal "
          "and strict accuracy above is the share of test rows where the model chose another optimal move."]
    sens = [r for r in result.get("label_sensitivity", []) if r.get("labels") == "goal-closest"]
    if sens:
        col = sens[0]["column"]
        ci = [c["label"] for c in result["columns"]].index(col)
        L += ["- Tie-breaking moves strict accuracy. Each model once more on " + col + " (row split), every label "
              "re-chosen among the same optimal moves as the one nearest the goal bearing (another valid A* "
              "tie-break):", "",
              "| Model | paper | ours, A*'s labels | ours, goal-nearest labels | paper inside that band |",
              "| --- | --- | --- | --- | --- |"]
        inside_all = []
        for r in sorted(sens, key=lambda r: MODEL_NAMES.index(r["model"])):
            ours = _lookup(recs, r["model"], col, "row")
            paper = PAPER_TABLE3[r["model"]][ci]
            inside = ours is not None and min(ours, r["accuracy"]) - TOLERANCE <= paper <= max(ours, r["accuracy"]) + TOLERANCE
            inside_all.append(inside)
            L.append(f"| {PAPER_NAMES[r['model']]} | {paper:.3f} | {_fmt(ours)} | {r['accuracy']:.3f} | "
                     f"{'yes' if inside else 'no'} |")
        ordered = sorted(sens, key=lambda r: MODEL_NAMES.index(r["model"]))
        missed = [PAPER_NAMES[r["model"]] for r, ok in zip(ordered, inside_all) if not ok]
        L += ["", f"  The paper's value lies within ±{TOLERANCE} of the band between the two tie-breaks for "
              f"{sum(inside_all)} of {len(inside_all)} models: which optimal move an expert labels, not the "
              "learner, can account for differences of that size on the Dist+Dir columns."
              + (f" Not accounted for this way: {', '.join(missed)}." if missed else ""), ""]
    L.append("- goal_direction: the paper's code computed the same bearing as ours (atan2(dx, dy): clockwise from "
             "north, the jump at north) divided by 2π; the scale does not matter to trees, and standardisation "
             "removes it for the scaled models.")
    raw = [r for r in result.get("label_sensitivity", []) if r.get("scale") is False]
    if raw:
        col = raw[0]["column"]
        ci = [c["label"] for c in result["columns"]].index(col)
        L += ["- Scaling: the paper's code fed raw features to every model; we standardise for "
              + ", ".join(sorted(SCALED)) + ". The same models on raw features, " + col + " (row split):", "",
              "| Model | paper | ours, standardised | ours, raw features |", "| --- | --- | --- | --- |"]
        for r in sorted(raw, key=lambda r: MODEL_NAMES.index(r["model"])):
            L.append(f"| {PAPER_NAMES[r['model']]} | {PAPER_TABLE3[r['model']][ci]:.3f} | "
                     f"{_fmt(_lookup(recs, r['model'], col, 'row'))} | {r['accuracy']:.3f} |")
        L.append("")
    L += ["", "## Time", ""]
    L += ["Each run of `gridnav reproduce table3` that went into this report (other work on the machine "
          "inflates wall seconds, not CPU seconds; on an idle machine the wall clock approaches CPU seconds / "
          "workers, bounded below by the longest job):", ""]
    L += _runs_table(_log_of(result))
    longest = max((r.get("fit_cpu_seconds", 0.0) + r.get("predict_cpu_seconds", 0.0) for r in recs), default=0.0)
    L.append("")
    L.append(f"The longest single job: {longest:.0f} CPU seconds.")
    L += ["", "Seconds per model, single-threaded inside each worker: fit wall (fit CPU) / predict wall. CPU "
          "seconds do not grow with other load on the machine; wall seconds do.", "",
          "| Model | " + " | ".join(f"{c} ({s})" for s in splits for c in cols) + " |",
          "| --- |" + " --- |" * (len(cols) * len(splits))]
    for m in models:
        cells = []
        for s in splits:
            for c in cols:
                f = _lookup(recs, m, c, s, "fit_seconds")
                fc = _lookup(recs, m, c, s, "fit_cpu_seconds")
                p = _lookup(recs, m, c, s, "predict_seconds")
                cells.append("n/a" if f is None else f"{f:.1f} ({_fmt(fc, 1)}) / {p:.1f}")
        L.append(f"| {PAPER_NAMES[m]} | " + " | ".join(cells) + " |")
    L += ["", "![Table 3: paper vs ours](table3.png)", ""]
    return "\n".join(L)


def table3_chart(result: dict, path: Path) -> Path:
    """Grouped bars per model: paper, ours (row split), ours (world split), world any-optimal."""
    cols = [c["label"] for c in result["columns"]]
    recs = result["records"]
    models = [m for m in MODEL_NAMES if any(r["model"] == m for r in recs)]
    fig = new_figure(14, 8, dpi=110)
    axes = fig.subplots(2, 2, sharey=True).ravel()
    series = [("paper", None, "#9e9e9e"), ("ours, row split", ("row", "accuracy"), "#1f77b4"),
              ("ours, world split", ("world", "accuracy"), "#ff7f0e"),
              ("ours, world, any-optimal", ("world", "optimal_move_accuracy"), "#2ca02c")]
    series = [s for s in series if s[1] is None or s[1][0] in result["splits"]]
    width = 0.8 / len(series)
    x = np.arange(len(models))
    for ax, (ci, c) in zip(axes, enumerate(cols)):
        for si, (label, key, color) in enumerate(series):
            if key is None:
                vals = [PAPER_TABLE3[m][ci] for m in models]
            else:
                vals = [_lookup(recs, m, c, key[0], key[1]) or 0.0 for m in models]
            ax.bar(x + (si - (len(series) - 1) / 2) * width, vals, width, label=label, color=color)
        ax.set_title(c)
        ax.set_xticks(x, models)
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("test accuracy")
    axes[2].set_ylabel("test accuracy")
    axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle("Table 3: paper vs gridnav (strict accuracy unless noted)")
    return save_png(fig, path, bbox_inches="tight")


def write_table3(result: dict, out_dir="reports", merge: bool = True) -> dict:
    """Write table3.md, table3.csv, table3.json and table3.png into ``out_dir`` (merging with an
    earlier table3.json there, so a row run and a world run end up in one report)."""
    from ..files import write_text_atomic

    out = Path(out_dir)
    jpath = out / "table3.json"
    if merge and jpath.is_file():
        try:
            result = merge_results(json.loads(jpath.read_text()), result)
        except (OSError, json.JSONDecodeError, KeyError):
            pass
    paths = {"json": write_text_atomic(jpath, json.dumps(result, indent=1) + "\n"),
             "csv": write_text_atomic(out / "table3.csv", _csv(table3_rows(result))),
             "png": table3_chart(result, out / "table3.png")}
    paths["md"] = write_text_atomic(out / "table3.md", table3_markdown(result))
    return {"result": result, "paths": paths}


# -- Table 4 ----------------------------------------------------------------------------------
OVERFIT_CHECK = ((64, 32), (256, 128), (256, 256, 256))
"""Architectures retrained without early stopping for a fixed 100 epochs by ``overfit_check``."""


def run_table4(data_dir="data", splits=("row",), seed: int = SEED, workers: int | None = None,
               seed_repeats: int = 2, runs: int | None = None, max_epochs: int | None = None,
               overfit_check: bool = False, progress: ProgressFn | None = None) -> dict:
    """Train the twelve MLPs of Table 4 (and ``seed_repeats`` extra seeds of the paper's best,
    [64, 32], to show the seed-to-seed spread); returns a JSON-able dict."""
    t0 = time.perf_counter()
    load0 = _machine()["load_average_1_5_15"]
    col = TABLE4_COLUMN
    df, path = cached_dataset(col.preset, data_dir, runs)
    extra = {} if max_epochs is None else {"max_epochs": max_epochs}
    jobs = []
    for split in splits:
        for layers, _ in PAPER_TABLE4:
            jobs.append({"model": "mlp", "features": col.features, "split": split, "seed": seed,
                         "column": col.label, "dataset": col.preset, "data": str(path),
                         "params": {"hidden_layers": list(layers), **extra},
                         "_cost": -sum(a * b for a, b in zip((10,) + layers, layers + (8,)))})
    for r in range(seed_repeats):
        jobs.append({"model": "mlp", "features": col.features, "split": "row", "seed": seed + 1 + r,
                     "split_seed": seed, "column": col.label, "dataset": col.preset, "data": str(path),
                     "params": {"hidden_layers": [64, 32], **extra}, "repeat": True, "_cost": 0})
    if overfit_check:  # a fixed budget without early stopping, as a Keras-style training loop
        for layers in OVERFIT_CHECK:
            jobs.append({"model": "mlp", "features": col.features, "split": "row", "seed": seed,
                         "column": col.label, "dataset": col.preset, "data": str(path),
                         "params": {"hidden_layers": list(layers), "early_stopping": False,
                                    "max_epochs": max_epochs or 100}, "overfit": True,
                         "_cost": -10 * sum(a * b for a, b in zip((10,) + layers, layers + (8,)))})
    for i, j in enumerate(jobs):
        j["id"] = i
    order = sorted(jobs, key=lambda j: j.pop("_cost"))
    results = run_jobs(order, workers, progress)
    overfit_ids = {j["id"] for j in jobs if j.get("overfit")}
    repeat_ids = {j["id"] for j in jobs if j.get("repeat")} | overfit_ids
    n_workers = default_n_jobs() if workers is None else workers
    log = [_run_entry("table4 " + "+".join(splits), results, time.perf_counter() - t0, n_workers, load0)]
    return {"table": 4, "gridnav_version": __version__, "seed": seed, "splits": list(splits), "runs": runs,
            "column": col.__dict__, "dataset": {**tie_statistics(df), "path": str(path)},
            "records": sorted([r for r in results if r["id"] not in repeat_ids], key=lambda r: r["id"]),
            "seed_repeats": [r for r in results if r["id"] in repeat_ids - overfit_ids], "run_log": log,
            "no_early_stopping": [r for r in results if r["id"] in overfit_ids],
            "wall_seconds": time.perf_counter() - t0,
            "workers": default_n_jobs() if workers is None else workers,
            "machine": {**_machine(), "load_average_at_start": load0}}


def _t4(result, layers, split="row", key="accuracy"):
    for r in result["records"]:
        if tuple(r["params"]["hidden_layers"]) == tuple(layers) and r["split"] == split:
            return r[key]
    return None


def table4_noise(result: dict) -> float:
    """The smallest accuracy difference between two architectures that one run each resolves:
    two binomial standard errors of a difference on the test rows (2 * sqrt(2) * SE), or the
    measured spread between training seeds of one architecture, whichever is larger."""
    recs = result["records"]
    n = recs[0]["n_test"] if recs else round(0.2 * PAPER_ROWS[TABLE4_COLUMN.preset])
    acc = float(np.mean([r["accuracy"] for r in recs])) if recs else 0.82
    se = math.sqrt(acc * (1 - acc) / n)
    base = _t4(result, (64, 32)) if recs else None
    reps = [r["accuracy"] for r in result.get("seed_repeats", [])]
    spread = (max(reps + [base]) - min(reps + [base])) if reps and base is not None else 0.0
    return max(2 * math.sqrt(2) * se, spread)


def _verdict(diff: float, noise: float) -> str:
    return "yes" if diff > noise else ("no" if diff < -noise else "within noise")


def table4_checks(result: dict, split: str = "row") -> list[dict]:
    """The paper's conclusions, each judged on the paper's numbers and on ours: "yes", "no", or
    "within noise" when the difference is below :func:`table4_noise` (the same threshold for both)."""
    paper = {layers: acc for layers, acc in PAPER_TABLE4}
    ours = {layers: _t4(result, layers, split) for layers, _ in PAPER_TABLE4}
    if any(v is None for v in ours.values()):
        return []
    noise = table4_noise(result)
    two = [lay for lay in paper if len(lay) == 2]
    three = [lay for lay in paper if len(lay) == 3]
    wide = [(256, 128), (256, 128, 64), (128, 128, 128), (256, 256, 256)]
    medium = [lay for lay in paper if lay not in wide]
    checks = []

    def add(claim, show, diff):
        checks.append({"claim": claim, "paper": show(paper), "ours": show(ours), "paper_diff": diff(paper),
                       "ours_diff": diff(ours), "noise": noise, "paper_holds": _verdict(diff(paper), noise),
                       "ours_holds": _verdict(diff(ours), noise)})

    best = lambda d, group: max(group, key=lambda lay: d[lay])  # noqa: E731
    mean = lambda d, group: float(np.mean([d[lay] for lay in group]))  # noqa: E731
    add("best 2-layer >= best 3-layer",
        lambda d: f"{list(best(d, two))} {d[best(d, two)]:.3f} vs {list(best(d, three))} {d[best(d, three)]:.3f}",
        lambda d: d[best(d, two)] - d[best(d, three)])
    add("mean 2-layer >= mean 3-layer", lambda d: f"{mean(d, two):.4f} vs {mean(d, three):.4f}",
        lambda d: mean(d, two) - mean(d, three))
    for funnel, expanding in (((32, 16), (16, 32)), ((64, 32), (32, 64)), ((64, 32, 16), (16, 32, 64))):
        add(f"funnel {list(funnel)} >= expanding {list(expanding)}",
            lambda d, f=funnel, e=expanding: f"{d[f]:.3f} vs {d[e]:.3f}",
            lambda d, f=funnel, e=expanding: d[f] - d[e])
    add("[64, 32] is the best architecture", lambda d: f"[64, 32] {d[(64, 32)]:.3f}, best {list(best(d, d))} {max(d.values()):.3f}",
        lambda d: (d[(64, 32)] - max(v for k, v in d.items() if k != (64, 32))))
    add("the four widest nets score below every other",
        lambda d: f"widest at most {max(d[w] for w in wide):.3f}, others at least {min(d[m] for m in medium):.3f}",
        lambda d: min(d[m] for m in medium) - max(d[w] for w in wide))
    add("the four widest nets score below the others on average",
        lambda d: f"{mean(d, wide):.4f} vs {mean(d, medium):.4f}", lambda d: mean(d, medium) - mean(d, wide))
    return checks


def table4_markdown(result: dict) -> str:
    recs = result["records"]
    splits = result["splits"]
    n_test = recs[0]["n_test"] if recs else 0
    L = ["# Table 4, reproduced", "",
         f"gridnav {result['gridnav_version']}; the torch MLP (ReLU, Adam lr 1e-3, batch 200, L2 1e-4, early "
         f"stopping on 10% of the training rows, patience 10) on {result['column']['label']} "
         f"(preset {result['column']['preset']}, feature set dist+dir), 80/20 row split, seed {result['seed']}. "
         "Regenerate with `gridnav reproduce table4 --out reports/`.", ""]
    head = "| Architecture | Layer sizes | paper | ours (row) | ours - paper | any-optimal (row) | epochs (best) | fit s (cpu) |"
    extra = " ours (world) | any-optimal (world) |" if "world" in splits else ""
    L += [head + extra, "|" + " --- |" * (8 + (2 if extra else 0))]
    for layers, p in PAPER_TABLE4:
        o = _t4(result, layers)
        row = [f"{len(layers)}-layer MLP", str(list(layers)), f"{p:.3f}"]
        if o is None:
            row += ["n/a"] * 5
        else:
            rec = next(r for r in recs if tuple(r["params"]["hidden_layers"]) == layers and r["split"] == "row")
            d = o - p
            row += [f"{o:.3f}", f"**{d:+.3f}**" if abs(d) > TOLERANCE else f"{d:+.3f}",
                    f"{rec['optimal_move_accuracy']:.3f}", f"{rec.get('epochs', '?')} ({rec.get('best_epoch', '?')})",
                    f"{rec['fit_seconds']:.0f} ({_fmt(rec.get('fit_cpu_seconds'), 0)})"]
        if extra:
            row += [_fmt(_t4(result, layers, "world")), _fmt(_t4(result, layers, "world", "optimal_move_accuracy"))]
        L.append("| " + " | ".join(row) + " |")
    se = math.sqrt(0.84 * 0.16 / n_test) if n_test else float("nan")
    reps = result.get("seed_repeats", [])
    base = _t4(result, (64, 32))
    L += ["", f"Noise: the binomial standard error of one accuracy on {n_test:,} test rows is {se:.4f}."]
    if reps and base is not None:
        accs = [base] + [r["accuracy"] for r in reps]
        L.append(f"[64, 32] trained with model seeds {[result['seed']] + [r['seed'] for r in reps]} (same split) scores "
                 f"{', '.join(f'{a:.3f}' for a in accs)} (spread {max(accs) - min(accs):.3f}): differences between "
                 "architectures smaller than that are not resolved by one run each, in the paper or here.")
    checks = table4_checks(result)
    L += ["", "## The paper's conclusions, checked", ""]
    if checks:
        L += [f"A claim holds (yes) when its difference exceeds {checks[0]['noise']:.4f}, fails (no) below minus that, "
              "and is within noise otherwise; the threshold is the larger of two standard errors of a difference "
              "between two accuracies on this many test rows and the seed spread above, and it applies to the "
              "paper's numbers too (its test set is as large).", "",
              "| claim | paper | ours | holds (paper) | holds (ours) |", "| --- | --- | --- | --- | --- |"]
        for c in checks:
            o = c["ours_holds"]
            L.append(f"| {c['claim']} | {c['paper']} | {c['ours']} | {c['paper_holds']} | "
                     f"{'**' + o + '**' if o != c['paper_holds'] else o} |")
        agree = sum(c["ours_holds"] == c["paper_holds"] for c in checks)
        L += ["", f"Ours agrees with the paper's verdict on {agree} of {len(checks)} claims."]
    over = result.get("no_early_stopping") or []
    if over:
        L += ["", "## Without early stopping", "",
              "The same nets trained for a fixed 100 epochs with no validation hold-out (as a plain Keras-style "
              "loop would), against the early-stopped runs above:", "",
              "| Layer sizes | early stopping (above) | 100 epochs, no early stopping | paper |", "| --- | --- | --- | --- |"]
        paper = dict(PAPER_TABLE4)
        for r in sorted(over, key=lambda r: OVERFIT_CHECK.index(tuple(r["params"]["hidden_layers"]))):
            lay = tuple(r["params"]["hidden_layers"])
            L.append(f"| {list(lay)} | {_fmt(_t4(result, lay))} | {r['accuracy']:.3f} | {paper[lay]:.3f} |")
        noise = table4_noise(result)
        drops = {tuple(r["params"]["hidden_layers"]): (_t4(result, tuple(r["params"]["hidden_layers"])) or float("nan"))
                 - r["accuracy"] for r in over}
        wide_drop = [d for lay, d in drops.items() if sum(lay) >= 384]
        narrow_drop = [d for lay, d in drops.items() if sum(lay) < 384]
        if wide_drop and narrow_drop and min(wide_drop) > noise and max(narrow_drop) <= noise:
            L += ["", f"With a fixed budget the wide nets lose {min(wide_drop):.3f} to {max(wide_drop):.3f} (over-fitting; "
                  f"noise {noise:.4f}) while [64, 32] does not, which is the paper's pattern; early stopping, this "
                  "project's default, removes it."]
        else:
            L += ["", "Accuracy lost without early stopping: " + ", ".join(f"{list(k)} {v:+.3f}" for k, v in drops.items())
                  + f" (noise {noise:.4f})."]
    diffs = [_t4(result, lay) - p for lay, p in PAPER_TABLE4 if _t4(result, lay) is not None]
    if diffs:
        L += ["", f"Ours minus the paper's: from {min(diffs):+.3f} to {max(diffs):+.3f} (mean {np.mean(diffs):+.3f}). "
              "Which of several optimal moves is the label depends on the expert's tie-breaking (table3.md measures "
              "it); the any-optimal column shows how often the prediction is an optimal move."]
    if result.get("runs") is not None:
        L += ["", f"A shrunken run ({result['runs']} runs): not comparable to the paper's numbers."]
    L += ["", "## Time", "",
          "Runs that went into this report (other work on the machine inflates wall seconds, not CPU seconds):", ""]
    L += _runs_table(_log_of(result))
    L += [
          "", "![Table 4: paper vs ours](table4.png)", ""]
    return "\n".join(L)


def table4_chart(result: dict, path: Path) -> Path:
    labels = [str(list(lay)) for lay, _ in PAPER_TABLE4]
    x = np.arange(len(labels))
    series = [("paper", [p for _, p in PAPER_TABLE4], "#9e9e9e"),
              ("ours, row split", [_t4(result, lay) or 0.0 for lay, _ in PAPER_TABLE4], "#1f77b4"),
              ("ours, row, any-optimal", [_t4(result, lay, "row", "optimal_move_accuracy") or 0.0 for lay, _ in PAPER_TABLE4], "#2ca02c")]
    if "world" in result["splits"]:
        series.insert(2, ("ours, world split", [_t4(result, lay, "world") or 0.0 for lay, _ in PAPER_TABLE4], "#ff7f0e"))
    fig = new_figure(13, 5, dpi=110)
    ax = fig.subplots()
    w = 0.8 / len(series)
    for si, (label, vals, color) in enumerate(series):
        ax.bar(x + (si - (len(series) - 1) / 2) * w, vals, w, label=label, color=color)
    ax.set_xticks(x, labels, rotation=30, ha="right")
    lo = min(min(v for v in s[1] if v > 0) for s in series)
    ax.set_ylim(max(0.0, lo - 0.05), 1.0)
    ax.set_ylabel("test accuracy")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("Table 4: MLP architectures on Dist+Dir+3W_10k, paper vs gridnav")
    return save_png(fig, path, bbox_inches="tight")


def write_table4(result: dict, out_dir="reports", merge: bool = True) -> dict:
    """Write table4.md, table4.csv, table4.json and table4.png into ``out_dir``."""
    from ..files import write_text_atomic

    out = Path(out_dir)
    jpath = out / "table4.json"
    if merge and jpath.is_file():
        try:
            old = json.loads(jpath.read_text())
            repeats = result.get("seed_repeats") or old.get("seed_repeats", [])
            over = result.get("no_early_stopping") or old.get("no_early_stopping", [])
            result = merge_results(old, result)
            result["seed_repeats"] = repeats
            result["no_early_stopping"] = over
        except (OSError, json.JSONDecodeError, KeyError):
            pass
    rows = []
    for layers, p in PAPER_TABLE4:
        for r in result["records"]:
            if tuple(r["params"]["hidden_layers"]) == layers:
                rows.append({"architecture": f"{len(layers)}-layer MLP", "layer_sizes": " ".join(map(str, layers)),
                             "split": r["split"], "paper": p if r["split"] == "row" else None,
                             "ours": round(r["accuracy"], 4),
                             "difference": round(r["accuracy"] - p, 4) if r["split"] == "row" else None,
                             "optimal_move_accuracy": round(r["optimal_move_accuracy"], 4),
                             "epochs": r.get("epochs"), "best_epoch": r.get("best_epoch"),
                             "fit_seconds": round(r["fit_seconds"], 2),
                             "fit_cpu_seconds": round(r.get("fit_cpu_seconds", float("nan")), 2),
                             "n_train": r["n_train"], "n_test": r["n_test"]})
    paths = {"json": write_text_atomic(jpath, json.dumps(result, indent=1) + "\n"),
             "csv": write_text_atomic(out / "table4.csv", _csv(rows)),
             "png": table4_chart(result, out / "table4.png")}
    paths["md"] = write_text_atomic(out / "table4.md", table4_markdown(result))
    return {"result": result, "paths": paths}
