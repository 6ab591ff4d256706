"""The paper's Table 3, reproduced under its protocol and scored honestly beside it.

``run_table3`` trains the seven models on the four dataset columns of Table 3 (the datasets are
the presets of :mod:`gridnav.dataset`, labelled by the paper's expert, generated once into
``data_dir`` and reused) under the paper's protocol: StandardScaler first for all seven models
(trees and Gaussian NB are unchanged by it), the 80/20 unstratified row split
``train_test_split(test_size=0.2, random_state=42)``, and the paper's MLP, scikit-learn's
MLPClassifier (100, 50) without early stopping (:func:`~gridnav.experiments.training.paper_mlp`);
for the honest table the same models on the world split. It
returns a plain dict (JSON-able) that ``write_table3`` turns into markdown, CSV, JSON and a
grouped bar chart; nothing here prints (progress goes to an optional callback).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .._version import __version__
from ..errors import ConfigError
from ..models import MODEL_NAMES, PAPER_NAMES, SCALED, check_model_name, default_n_jobs
from ..plots import new_figure, save_png
from .jobs import ProgressFn, cached_dataset, machine_info, run_entry, run_jobs, tie_statistics
from .paper import PAPER_ROWS, PAPER_TABLE3, SEED, TABLE3_COLUMNS, TOLERANCE
from .report import csv_text, fmt, log_of, merge_results, runs_table, text

_COST = {"svm": 0, "mlp": 1, "rf": 2, "xgb": 3, "logreg": 4, "knn": 5, "nb": 6}
"""Longest jobs first (by model), so the worker pool ends together."""


def run_table3(data_dir="data", models=MODEL_NAMES, splits=("row", "world"), seed: int = SEED,
               workers: int | None = None, sensitivity: bool = True, runs: int | None = None,
               progress: ProgressFn | None = None, executor=None) -> dict:
    """Train and score every (model, column, split) of Table 3; returns a JSON-able dict.
    ``runs`` shrinks every dataset to that many runs (smoke tests; not comparable to the paper).
    ``executor`` (:mod:`gridnav.parallel`, e.g. Ray) runs the jobs instead of ``workers`` processes."""
    for m in models:
        check_model_name(m)
    for s in splits:
        if s not in ("row", "world"):
            raise ConfigError("split", s, "row or world")
    t0 = time.perf_counter()
    load0 = machine_info()["load_average_1_5_15"]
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
                jobs.append({**_protocol(m), "features": col.features, "split": split, "seed": seed,
                             "column": col.label, "dataset": col.preset, "data": paths[col.preset],
                             "_cost": (_COST[m], -ci)})
    if sensitivity:  # every model once more on Dist+Dir_3k, labels re-chosen by another tie-break
        col = TABLE3_COLUMNS[1]
        for m in models:
            jobs.append({**_protocol(m), "features": col.features, "split": "row", "seed": seed,
                         "column": col.label, "dataset": col.preset, "data": paths[col.preset],
                         "labels": "goal-closest", "variant": "labels", "_cost": (_COST[m], -1)})
        for m in (m for m in models if m in SCALED and m != "mlp"):  # what scaling does: raw features
            jobs.append({"model": m, "features": col.features, "split": "row", "seed": seed,
                         "column": col.label, "dataset": col.preset, "data": paths[col.preset],
                         "scale": False, "variant": "raw", "_cost": (_COST[m], -1)})
    for i, j in enumerate(jobs):
        j["id"] = i
    order = sorted(jobs, key=lambda j: j.pop("_cost"))
    results = run_jobs(order, workers, progress, executor)
    if executor is not None:  # the run log names the CPUs the jobs ran on
        workers = executor.parallelism
    records = [r for r in results if "variant" not in r]
    sens = [r for r in results if "variant" in r]
    n_workers = default_n_jobs() if workers is None else workers
    what = "+".join(list(splits) + (["sensitivity"] if sensitivity else []))
    log = [run_entry(f"table3 {what}", results, time.perf_counter() - t0, n_workers, load0)]
    return {"table": 3, "gridnav_version": __version__, "seed": seed, "splits": list(splits), "runs": runs,
            "models": list(models), "columns": [c.__dict__ for c in TABLE3_COLUMNS], "datasets": datasets,
            "records": sorted(records, key=lambda r: r["id"]), "label_sensitivity": sens, "run_log": log,
            "wall_seconds": time.perf_counter() - t0,
            "workers": default_n_jobs() if workers is None else workers,
            "machine": {**machine_info(), "load_average_at_start": load0}}


def _protocol(model: str) -> dict:
    """The paper's protocol for ``model``: standardised features; the mlp is the paper's."""
    return {"model": model, "scale": True, **({"protocol": "paper"} if model == "mlp" else {})}


def _lookup(records, model, column, split, key="accuracy"):
    for r in records:
        if r["model"] == model and r.get("column") == column and r["split"] == split:
            return r[key]
    return None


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


def _paper_protocol(result: dict, cols: list[str], models: list[str]) -> list[str]:
    recs = result["records"]
    L = ["## Under the paper's protocol", "", text("t3.row_protocol", tolerance=TOLERANCE), ""]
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
    return L


def _other_splits(result: dict, cols: list[str], models: list[str]) -> list[str]:
    recs = result["records"]
    splits = result["splits"]
    L = []
    if "world" in splits:
        L += ["## The honest table: world split", "", text("t3.world_split"), ""]
        for key, title in (("accuracy", "Strict accuracy"), ("optimal_move_accuracy", "Any-optimal accuracy")):
            L += [f"**{title}** (row / world)", "", "| Model | " + " | ".join(cols) + " |", "| --- |" + " --- |" * len(cols)]
            for m in models:
                cells = [f"{fmt(_lookup(recs, m, c, 'row', key))} / {fmt(_lookup(recs, m, c, 'world', key))}" for c in cols]
                L.append(f"| {PAPER_NAMES[m]} | " + " | ".join(cells) + " |")
            L.append("")
    elif "row" in splits:
        L += ["## Any-optimal accuracy (row split)", "", text("t3.any_optimal"), "",
              "| Model | " + " | ".join(cols) + " |", "| --- |" + " --- |" * len(cols)]
        for m in models:
            L.append(f"| {PAPER_NAMES[m]} | " + " | ".join(fmt(_lookup(recs, m, c, 'row', 'optimal_move_accuracy')) for c in cols) + " |")
        L.append("")
    return L


def _explanations(result: dict) -> list[str]:
    recs = result["records"]
    L = ["## Measured explanations of the differences", ""]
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
        L.append(text("t3.row_counts", walls=walls, rel3k=rel["paper-3k"], rel10k=rel["paper-10k"]))
    else:
        L += ["", text("t3.shrunken", runs=result.get("runs"))]
    L.append(text("t3.strict_vs_any"))
    sens = [r for r in result.get("label_sensitivity", []) if r.get("variant") == "labels"]
    if sens:
        col = sens[0]["column"]
        ci = [c["label"] for c in result["columns"]].index(col)
        L += [text("t3.tie_break_intro", column=col), "",
              "| Model | paper | ours, the paper's expert | ours, goal-nearest labels | paper inside that band |",
              "| --- | --- | --- | --- | --- |"]
        inside_all = []
        for r in sorted(sens, key=lambda r: MODEL_NAMES.index(r["model"])):
            ours = _lookup(recs, r["model"], col, "row")
            paper = PAPER_TABLE3[r["model"]][ci]
            inside = ours is not None and min(ours, r["accuracy"]) - TOLERANCE <= paper <= max(ours, r["accuracy"]) + TOLERANCE
            inside_all.append(inside)
            L.append(f"| {PAPER_NAMES[r['model']]} | {paper:.3f} | {fmt(ours)} | {r['accuracy']:.3f} | "
                     f"{'yes' if inside else 'no'} |")
        ordered = sorted(sens, key=lambda r: MODEL_NAMES.index(r["model"]))
        missed = [PAPER_NAMES[r["model"]] for r, ok in zip(ordered, inside_all) if not ok]
        L += ["", "  " + text("t3.tie_break_summary", tolerance=TOLERANCE, inside=sum(inside_all), total=len(inside_all))
              + (f" Not accounted for this way: {', '.join(missed)}." if missed else ""), ""]
    L.append(text("t3.goal_direction"))
    raw = [r for r in result.get("label_sensitivity", []) if r.get("variant") == "raw"]
    if raw:
        col = raw[0]["column"]
        ci = [c["label"] for c in result["columns"]].index(col)
        L += [text("t3.scaling", scaled=", ".join(sorted({r["model"] for r in raw})), column=col), "",
              "| Model | paper | ours, standardised | ours, raw features |", "| --- | --- | --- | --- |"]
        for r in sorted(raw, key=lambda r: MODEL_NAMES.index(r["model"])):
            L.append(f"| {PAPER_NAMES[r['model']]} | {PAPER_TABLE3[r['model']][ci]:.3f} | "
                     f"{fmt(_lookup(recs, r['model'], col, 'row'))} | {r['accuracy']:.3f} |")
        L.append("")
    return L


def _time(result: dict, cols: list[str], models: list[str]) -> list[str]:
    recs = result["records"]
    splits = result["splits"]
    L = ["", "## Time", "", text("t3.time"), ""]
    L += runs_table(log_of(result))
    longest = max((r.get("fit_cpu_seconds", 0.0) + r.get("predict_cpu_seconds", 0.0) for r in recs), default=0.0)
    L += ["", f"The longest single job: {longest:.0f} CPU seconds."]
    L += ["", text("t3.seconds_per_model"), "",
          "| Model | " + " | ".join(f"{c} ({s})" for s in splits for c in cols) + " |",
          "| --- |" + " --- |" * (len(cols) * len(splits))]
    for m in models:
        cells = []
        for s in splits:
            for c in cols:
                f = _lookup(recs, m, c, s, "fit_seconds")
                fc = _lookup(recs, m, c, s, "fit_cpu_seconds")
                p = _lookup(recs, m, c, s, "predict_seconds")
                cells.append("n/a" if f is None else f"{f:.1f} ({fmt(fc, 1)}) / {p:.1f}")
        L.append(f"| {PAPER_NAMES[m]} | " + " | ".join(cells) + " |")
    return L


def table3_markdown(result: dict) -> str:
    """The Table 3 report (markdown) of a result of :func:`run_table3`."""
    cols = [c["label"] for c in result["columns"]]
    models = [m for m in MODEL_NAMES if any(r["model"] == m for r in result["records"])]
    L = ["# Table 3, reproduced", "", text("t3.intro", version=result["gridnav_version"], seed=result["seed"]), ""]
    if "row" in result["splits"]:
        L += _paper_protocol(result, cols, models)
    L += _other_splits(result, cols, models)
    L += _explanations(result)
    L += _time(result, cols, models)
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
    from ..files import file_set

    out = Path(out_dir)
    jpath = out / "table3.json"
    if merge and jpath.is_file():
        try:
            result = merge_results(json.loads(jpath.read_text()), result)
        except (OSError, json.JSONDecodeError, KeyError):
            pass
    with file_set(out) as tmp:
        (tmp / jpath.name).write_text(json.dumps(result, indent=1) + "\n")
        (tmp / "table3.csv").write_text(csv_text(table3_rows(result)))
        table3_chart(result, tmp / "table3.png")
        (tmp / "table3.md").write_text(table3_markdown(result))
    paths = {"json": jpath, "csv": out / "table3.csv", "png": out / "table3.png", "md": out / "table3.md"}
    return {"result": result, "paths": paths}
