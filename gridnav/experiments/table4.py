"""The paper's Table 4, reproduced: the twelve MLP architectures on the 3-wall 10k set, and the
paper's conclusions about them checked against a noise threshold, on its numbers and on ours.

The paper's way (``records``): each net is scikit-learn's MLPClassifier on standardised
features without early stopping (:func:`~gridnav.experiments.training.paper_mlp`, max_iter
500), on the paper's 80/20 unstratified row split. Beside it (``early_stopped``): gridnav's
torch MLP, which early-stops on a validation hold-out of the training rows.

``run_table4`` returns a plain dict (JSON-able) that ``write_table4`` turns into markdown, CSV,
JSON and a bar chart; nothing here prints (progress goes to an optional callback).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from .._version import __version__
from ..errors import ConfigError
from ..models import default_n_jobs
from ..plots import new_figure, save_png
from .jobs import ProgressFn, cached_dataset, machine_info, run_entry, run_jobs, tie_statistics
from .paper import PAPER_ROWS, PAPER_TABLE4, SEED, TABLE4_COLUMN, TOLERANCE
from .report import csv_text, fmt, log_of, merge_results, runs_table, text
from .training import PAPER_MLP_MAX_ITER

OVERFIT_CHECK = ((64, 32), (256, 128), (256, 256, 256))
"""Architectures retrained without early stopping for a fixed 100 epochs by ``overfit_check``."""


def run_table4(data_dir="data", splits=("row",), seed: int = SEED, workers: int | None = None,
               seed_repeats: int = 2, runs: int | None = None, max_epochs: int | None = None,
               overfit_check: bool = False, early_stopped: bool = True, layers=None,
               progress: ProgressFn | None = None, executor=None) -> dict:
    """Train the twelve MLPs of Table 4 the paper's way (and ``seed_repeats`` extra seeds of the
    paper's best, [64, 32], to show the seed-to-seed spread), and with ``early_stopped`` the same
    twelve as gridnav's early-stopped torch nets; returns a JSON-able dict. ``max_epochs`` caps
    every net's epochs (smoke tests); ``layers`` picks a subset of the architectures (the others
    show as n/a and the conclusions are not checked). ``executor`` (:mod:`gridnav.parallel`,
    e.g. Ray) runs the jobs instead of ``workers`` processes."""
    chosen = [lay for lay, _ in PAPER_TABLE4] if layers is None else [tuple(lay) for lay in layers]
    for lay in chosen:
        if lay not in dict(PAPER_TABLE4):
            raise ConfigError("layers", list(lay), "architectures of the paper's Table 4")
    t0 = time.perf_counter()
    load0 = machine_info()["load_average_1_5_15"]
    col = TABLE4_COLUMN
    df, path = cached_dataset(col.preset, data_dir, runs)
    extra = {} if max_epochs is None else {"max_epochs": max_epochs}
    paper_way = {"max_iter": PAPER_MLP_MAX_ITER if max_epochs is None else max_epochs}
    base = {"model": "mlp", "features": col.features, "column": col.label, "dataset": col.preset, "data": str(path)}
    jobs = []

    def size(layers):
        return sum(a * b for a, b in zip((10,) + tuple(layers), tuple(layers) + (8,)))

    for split in splits:
        for lay in chosen:
            jobs.append({**base, "split": split, "seed": seed, "protocol": "paper",
                         "params": {"hidden_layers": list(lay), **paper_way}, "_cost": -3 * size(lay)})
            if early_stopped:
                jobs.append({**base, "split": split, "seed": seed, "variant": "early-stopped",
                             "params": {"hidden_layers": list(lay), **extra}, "_cost": -size(lay)})
    for r in range(seed_repeats):
        jobs.append({**base, "split": "row", "seed": seed + 1 + r, "split_seed": seed, "protocol": "paper",
                     "params": {"hidden_layers": [64, 32], **paper_way}, "variant": "repeat", "_cost": 0})
    if overfit_check:  # gridnav's torch nets for a fixed budget without early stopping
        for layers in OVERFIT_CHECK:
            jobs.append({**base, "split": "row", "seed": seed,
                         "params": {"hidden_layers": list(layers), "early_stopping": False,
                                    "max_epochs": max_epochs or 100}, "variant": "overfit",
                         "_cost": -10 * size(layers)})
    for i, j in enumerate(jobs):
        j["id"] = i
    order = sorted(jobs, key=lambda j: j.pop("_cost"))
    results = sorted(run_jobs(order, workers, progress, executor), key=lambda r: r["id"])
    if executor is not None:  # the run log names the CPUs the jobs ran on
        workers = executor.parallelism
    n_workers = default_n_jobs() if workers is None else workers
    log = [run_entry("table4 " + "+".join(splits), results, time.perf_counter() - t0, n_workers, load0)]

    def part(variant):
        return [r for r in results if r.get("variant") == variant]

    return {"table": 4, "gridnav_version": __version__, "seed": seed, "splits": list(splits), "runs": runs,
            "column": col.__dict__, "dataset": {**tie_statistics(df), "path": str(path)},
            "records": part(None), "early_stopped": part("early-stopped"),
            "seed_repeats": part("repeat"), "run_log": log, "no_early_stopping": part("overfit"),
            "wall_seconds": time.perf_counter() - t0,
            "workers": default_n_jobs() if workers is None else workers,
            "machine": {**machine_info(), "load_average_at_start": load0}}


def _t4(result, layers, split="row", key="accuracy", part="records"):
    for r in result.get(part) or []:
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


def table4_checks(result: dict, split: str = "row", part: str = "records") -> list[dict]:
    """The paper's conclusions, each judged on the paper's numbers and on ours (``part``:
    "records", the paper's way, or "early_stopped"): "yes", "no", or "within noise" when the
    difference is below :func:`table4_noise` (the same threshold for both)."""
    paper = {layers: acc for layers, acc in PAPER_TABLE4}
    ours = {layers: _t4(result, layers, split, part=part) for layers, _ in PAPER_TABLE4}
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
    """The Table 4 report (markdown) of a result of :func:`run_table4`."""
    recs = result["records"]
    splits = result["splits"]
    n_test = recs[0]["n_test"] if recs else 0
    col = result["column"]
    L = ["# Table 4, reproduced", "",
         text("t4.intro", version=result["gridnav_version"], label=col["label"], preset=col["preset"],
              seed=result["seed"]), ""]
    head = ("| Architecture | Layer sizes | paper | ours, the paper's way (row) | ours - paper | any-optimal (row) "
            "| epochs | fit s (cpu) | gridnav, early-stopped (row) | epochs (best) |")
    extra = " ours (world) | any-optimal (world) |" if "world" in splits else ""
    L += [head + extra, "|" + " --- |" * (10 + (2 if extra else 0))]
    for layers, p in PAPER_TABLE4:
        o = _t4(result, layers)
        row = [f"{len(layers)}-layer MLP", str(list(layers)), f"{p:.3f}"]
        if o is None:
            row += ["n/a"] * 5
        else:
            rec = next(r for r in recs if tuple(r["params"]["hidden_layers"]) == layers and r["split"] == "row")
            d = o - p
            row += [f"{o:.3f}", f"**{d:+.3f}**" if abs(d) > TOLERANCE else f"{d:+.3f}",
                    f"{rec['optimal_move_accuracy']:.3f}", f"{rec.get('epochs', '?')}",
                    f"{rec['fit_seconds']:.0f} ({fmt(rec.get('fit_cpu_seconds'), 0)})"]
        es = next((r for r in result.get("early_stopped") or []
                   if tuple(r["params"]["hidden_layers"]) == layers and r["split"] == "row"), None)
        row += ["n/a", "n/a"] if es is None else [f"{es['accuracy']:.3f}", f"{es.get('epochs', '?')} ({es.get('best_epoch', '?')})"]
        if extra:
            row += [fmt(_t4(result, layers, "world")), fmt(_t4(result, layers, "world", "optimal_move_accuracy"))]
        L.append("| " + " | ".join(row) + " |")
    se = math.sqrt(0.84 * 0.16 / n_test) if n_test else float("nan")
    reps = result.get("seed_repeats", [])
    base = _t4(result, (64, 32))
    L += ["", text("t4.noise", n_test=n_test, se=se)]
    if reps and base is not None:
        accs = [base] + [r["accuracy"] for r in reps]
        L.append(text("t4.seed_spread", seeds=[result["seed"]] + [r["seed"] for r in reps],
                      accs=", ".join(f"{a:.3f}" for a in accs), spread=max(accs) - min(accs)))
    L += _checks_section(result)
    L += _no_early_stopping_section(result)
    diffs = [_t4(result, lay) - p for lay, p in PAPER_TABLE4 if _t4(result, lay) is not None]
    if diffs:
        L += ["", text("t4.ours_minus_paper", low=min(diffs), high=max(diffs), mean=np.mean(diffs))]
    if result.get("runs") is not None:
        L += ["", text("t4.shrunken", runs=result["runs"])]
    L += ["", "## Time", "", text("t4.time"), ""]
    L += runs_table(log_of(result))
    L += ["", "![Table 4: paper vs ours](table4.png)", ""]
    return "\n".join(L)


def _checks_section(result: dict) -> list[str]:
    checks = table4_checks(result)
    es = table4_checks(result, part="early_stopped") if result.get("early_stopped") else []
    L = ["", "## The paper's conclusions, checked", ""]
    if checks:
        L += [text("t4.verdict_rule", noise=checks[0]["noise"]), "",
              "| claim | paper | ours, the paper's way | holds (paper) | holds (ours, the paper's way) "
              "| holds (gridnav, early-stopped) |", "| --- | --- | --- | --- | --- | --- |"]
        for i, c in enumerate(checks):
            o = c["ours_holds"]
            e = es[i]["ours_holds"] if es else "n/a"
            L.append(f"| {c['claim']} | {c['paper']} | {c['ours']} | {c['paper_holds']} | "
                     f"{'**' + o + '**' if o != c['paper_holds'] else o} | {e} |")
        agree = sum(c["ours_holds"] == c["paper_holds"] for c in checks)
        L += ["", f"Ours, the paper's way, agrees with the paper's verdict on {agree} of {len(checks)} claims"
              + (f"; gridnav's early-stopped nets on {sum(c['ours_holds'] == c['paper_holds'] for c in es)}." if es else ".")]
    return L


def _no_early_stopping_section(result: dict) -> list[str]:
    over = result.get("no_early_stopping") or []
    if not over:
        return []
    L = ["", "## Without early stopping", "", text("t4.no_early_stopping"), "",
         "| Layer sizes | early stopping (above) | 100 epochs, no early stopping | paper |", "| --- | --- | --- | --- |"]
    paper = dict(PAPER_TABLE4)
    for r in sorted(over, key=lambda r: OVERFIT_CHECK.index(tuple(r["params"]["hidden_layers"]))):
        lay = tuple(r["params"]["hidden_layers"])
        L.append(f"| {list(lay)} | {fmt(_t4(result, lay))} | {r['accuracy']:.3f} | {paper[lay]:.3f} |")
    noise = table4_noise(result)
    drops = {tuple(r["params"]["hidden_layers"]): (_t4(result, tuple(r["params"]["hidden_layers"])) or float("nan"))
             - r["accuracy"] for r in over}
    wide_drop = [d for lay, d in drops.items() if sum(lay) >= 384]
    narrow_drop = [d for lay, d in drops.items() if sum(lay) < 384]
    if wide_drop and narrow_drop and min(wide_drop) > noise and max(narrow_drop) <= noise:
        L += ["", text("t4.overfitting", low=min(wide_drop), high=max(wide_drop), noise=noise)]
    else:
        L += ["", "Accuracy lost without early stopping: " + ", ".join(f"{list(k)} {v:+.3f}" for k, v in drops.items())
              + f" (noise {noise:.4f})."]
    return L


def table4_chart(result: dict, path: Path) -> Path:
    labels = [str(list(lay)) for lay, _ in PAPER_TABLE4]
    x = np.arange(len(labels))
    series = [("paper", [p for _, p in PAPER_TABLE4], "#9e9e9e"),
              ("ours, the paper's way, row split", [_t4(result, lay) or 0.0 for lay, _ in PAPER_TABLE4], "#1f77b4"),
              ("ours, row, any-optimal", [_t4(result, lay, "row", "optimal_move_accuracy") or 0.0 for lay, _ in PAPER_TABLE4], "#2ca02c")]
    if result.get("early_stopped"):
        series.insert(2, ("gridnav early-stopped, row split",
                          [_t4(result, lay, part="early_stopped") or 0.0 for lay, _ in PAPER_TABLE4], "#9467bd"))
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
    from ..files import file_set

    out = Path(out_dir)
    jpath = out / "table4.json"
    if merge and jpath.is_file():
        try:
            old = json.loads(jpath.read_text())
            keep = {k: result.get(k) or old.get(k, []) for k in ("seed_repeats", "no_early_stopping", "early_stopped")}
            result = merge_results(old, result)
            result.update(keep)
        except (OSError, json.JSONDecodeError, KeyError):
            pass
    rows = []
    for layers, p in PAPER_TABLE4:
        for r in list(result["records"]) + list(result.get("early_stopped") or []):
            if tuple(r["params"]["hidden_layers"]) == layers:
                rows.append({"architecture": f"{len(layers)}-layer MLP", "layer_sizes": " ".join(map(str, layers)),
                             "protocol": "paper" if r.get("protocol") == "paper" else "gridnav-early-stopped",
                             "split": r["split"], "paper": p if r["split"] == "row" else None,
                             "ours": round(r["accuracy"], 4),
                             "difference": round(r["accuracy"] - p, 4) if r["split"] == "row" else None,
                             "optimal_move_accuracy": round(r["optimal_move_accuracy"], 4),
                             "epochs": r.get("epochs"), "best_epoch": r.get("best_epoch"),
                             "fit_seconds": round(r["fit_seconds"], 2),
                             "fit_cpu_seconds": round(r.get("fit_cpu_seconds", float("nan")), 2),
                             "n_train": r["n_train"], "n_test": r["n_test"]})
    with file_set(out) as tmp:
        (tmp / jpath.name).write_text(json.dumps(result, indent=1) + "\n")
        (tmp / "table4.csv").write_text(csv_text(rows))
        table4_chart(result, tmp / "table4.png")
        (tmp / "table4.md").write_text(table4_markdown(result))
    paths = {"json": jpath, "csv": out / "table4.csv", "png": out / "table4.png", "md": out / "table4.md"}
    return {"result": result, "paths": paths}
