"""Exploratory analysis of a dataset: the paper's Figures 1-4 and its label-conflict analysis.

- Figure 1: distributions of the eight sensors, distance_to_goal, goal_direction, the action
  (and, ours, the number of optimal moves per row).
- Figure 2: run-level variability: each run's mean sensor reading, its distribution per sensor,
  and summary statistics.
- Label conflicts, the paper's way: every sensor quartile-binned (``pandas.qcut(q=4)``, duplicate
  edges dropped, as the paper's notebook), rows grouped by the binned sensor pattern with and
  without a quartile-binned goal_direction; a pattern *conflicts* when its rows carry more than
  one action. The same on exact raw values (the sensors, and the model feature sets dist and
  dist+dir). Each conflict is split into a *tie* (every action recorded in the group is an
  optimal move for every row of the group: only the expert's tie-breaking differs) or a
  *contradiction* (some row's label is not optimal for another row with the same pattern).
- Figures 3 and 4: linear discriminant analysis of the standardised features without and with
  goal_direction: rows projected on the first two discriminants, coloured by action, and the
  weight of each feature on the first discriminant, with LDA's held-out accuracy.

``eda_report(table, out_dir)`` writes the PNGs, ``eda.md`` embedding them, and ``eda.json``.
Plots use matplotlib's Agg canvas directly (no pyplot, no global backend switch).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..directions import NAMES
from ..errors import DatasetError
from ..features import FEATURE_SETS, SENSORS, feature_matrix
from ..plots import new_figure, save_png

EDA_COLUMNS = SENSORS + ["distance_to_goal", "goal_direction", "action", "optimal_actions", "run_id"]
PAPER_CONFLICTS = {"sensors": 0.317, "sensors+goal_direction": 0.088}
"""The paper's section 4.3: share of quartile-binned patterns with conflicting labels."""


def _check(table) -> None:
    missing = [c for c in EDA_COLUMNS if c not in table]
    if missing:
        raise DatasetError(f"data: missing columns needed for the analysis: {', '.join(missing)}")
    if len(table) == 0:
        raise DatasetError("data: the dataset has no rows")


def quartile_bins(values) -> np.ndarray:
    """Quartile bin (0..3, fewer where edges coincide) of each value: ``pandas.qcut(q=4,
    duplicates="drop")``, the paper's binning."""
    bins = pd.qcut(pd.Series(np.asarray(values, dtype=np.float64)), 4, labels=False, duplicates="drop")
    return np.nan_to_num(bins.to_numpy(dtype=np.float64), nan=0.0).astype(np.int64)  # a constant column: one bin


def conflicts(keys: pd.DataFrame, action, optimal_actions) -> dict:
    """Group rows by all columns of ``keys``; count patterns, conflicting patterns (more than one
    action), and split the conflicts into ties and contradictions (module docstring)."""
    action = np.asarray(action, dtype=np.int64)
    mask = np.asarray(optimal_actions, dtype=np.int64)
    keys = keys.reset_index(drop=True)
    gid = keys.groupby(list(keys.columns), sort=False, dropna=False).ngroup().to_numpy()
    n = int(gid.max()) + 1 if len(gid) else 0
    labels = np.zeros(n, dtype=np.int64)
    np.bitwise_or.at(labels, gid, np.left_shift(1, action))
    common = np.full(n, 0xFF, dtype=np.int64)
    np.bitwise_and.at(common, gid, mask)
    sizes = np.bincount(gid, minlength=n)
    n_labels = sum((labels >> i) & 1 for i in range(8))
    conflicting = n_labels > 1
    tie = conflicting & ((labels & common) == labels)
    c = int(conflicting.sum())
    t = int(tie.sum())
    return {"patterns": n, "conflicting": c, "conflicting_share": c / n if n else 0.0,
            "ties": t, "contradictions": c - t,
            "tie_share_of_conflicts": t / c if c else 0.0,
            "rows": int(sizes.sum()), "rows_in_conflicting_patterns": int(sizes[conflicting].sum()),
            "rows_in_conflicting_share": float(sizes[conflicting].sum() / sizes.sum()) if n else 0.0}


def conflict_analysis(table) -> dict:
    """The paper's quartile-binned conflict counts and the exact-value ones (see module doc)."""
    _check(table)
    action, mask = table["action"], table["optimal_actions"]
    q = pd.DataFrame({c: quartile_bins(table[c]) for c in SENSORS + ["goal_direction"]})
    raw = pd.DataFrame({c: np.asarray(table[c]) for c in SENSORS + ["distance_to_goal", "goal_direction"]})
    out = {
        "quartile": {
            "sensors": conflicts(q[SENSORS], action, mask),
            "sensors+goal_direction": conflicts(q[SENSORS + ["goal_direction"]], action, mask),
        },
        "exact": {
            "sensors": conflicts(raw[SENSORS], action, mask),
            "sensors+goal_direction": conflicts(raw[SENSORS + ["goal_direction"]], action, mask),
            "dist": conflicts(raw[FEATURE_SETS["dist"]], action, mask),
            "dist+dir": conflicts(raw[FEATURE_SETS["dist+dir"]], action, mask),
        },
        "paper": PAPER_CONFLICTS,
        "quartile_edges": {c: [float(e) for e in np.unique(np.quantile(np.asarray(table[c], dtype=np.float64),
                                                                         [0, 0.25, 0.5, 0.75, 1]))]
                           for c in SENSORS + ["goal_direction"]},
    }
    return out


def run_statistics(table) -> pd.DataFrame:
    """Per-run mean of each sensor (index: run_id)."""
    _check(table)
    return pd.DataFrame({c: np.asarray(table[c], dtype=np.float64) for c in SENSORS}
                        ).groupby(np.asarray(table["run_id"])).mean()


def run_summary(run_means: pd.DataFrame) -> pd.DataFrame:
    """count, mean, std, min, quartiles, max and skewness of each sensor's per-run means."""
    desc = run_means.describe().T
    desc["skew"] = run_means.skew()
    return desc


def lda_separability(table, features: str, seed: int = 0, max_rows: int = 200_000) -> dict:
    """LDA on the standardised feature set: explained variance, weights of the first
    discriminant (per feature, on the standardised scale), held-out accuracy (row split)."""
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
    from sklearn.model_selection import train_test_split
    from sklearn.preprocessing import StandardScaler

    X = feature_matrix(table, features)
    y = np.asarray(table["action"], dtype=np.int64)
    if len(X) > max_rows:
        keep = np.random.Generator(np.random.PCG64(seed)).choice(len(X), max_rows, replace=False)
        X, y = X[keep], y[keep]
    Xs = StandardScaler().fit_transform(X)
    Xtr, Xte, ytr, yte = train_test_split(Xs, y, test_size=0.2, random_state=seed)
    lda = LinearDiscriminantAnalysis().fit(Xtr, ytr)
    names = FEATURE_SETS[features]
    w = lda.scalings_[:, 0]
    return {"features": features, "feature_names": names,
            "explained_variance_ratio": [float(v) for v in lda.explained_variance_ratio_],
            "ld1_weights": {n: float(v) for n, v in zip(names, w)},
            "dominant_feature": names[int(np.argmax(np.abs(w)))],
            "heldout_accuracy": float(lda.score(Xte, yte)), "_lda": lda, "_X": Xs, "_y": y}


# -- figures ----------------------------------------------------------------------------------
def figure1(table, path: Path) -> Path:
    """Distributions of every feature, of the action, and of the number of optimal moves."""
    fig = new_figure(16, 11)
    axes = fig.subplots(3, 4).ravel()
    for ax, c in zip(axes, SENSORS):
        v = np.asarray(table[c])
        ax.hist(v, bins=np.arange(v.min(), v.max() + 2) - 0.5, color="#4c72b0", edgecolor="black", linewidth=0.3)
        ax.set_title(f"{c} ({NAMES[int(c[-1])]})")
        ax.set_xlabel("free cells")
    ax = axes[8]
    ax.hist(np.asarray(table["distance_to_goal"]), bins=30, color="#55a868", edgecolor="black", linewidth=0.3)
    ax.set_title("distance_to_goal")
    ax.set_xlabel("cells")
    ax = axes[9]
    ax.hist(np.asarray(table["goal_direction"]), bins=32, color="#c44e52", edgecolor="black", linewidth=0.3)
    ax.set_title("goal_direction")
    ax.set_xlabel("radians clockwise from north")
    ax = axes[10]
    counts = np.bincount(np.asarray(table["action"], dtype=np.int64), minlength=8)
    ax.bar(NAMES, counts, color="#8172b2")
    ax.set_title("action (the expert's move)")
    ax = axes[11]
    mask = np.asarray(table["optimal_actions"], dtype=np.int64)
    n_opt = sum(((mask >> i) & 1) for i in range(8))
    k = np.bincount(n_opt, minlength=9)[1:]
    ax.bar(np.arange(1, 9), k, color="#937860")
    ax.set_title("optimal moves per row (ours)")
    ax.set_xlabel("moves")
    for ax in axes:
        ax.set_ylabel("rows")
    fig.suptitle(f"Figure 1: variable distributions ({len(table):,} rows)")
    fig.tight_layout()
    return save_png(fig, path)


def figure2(run_means: pd.DataFrame, path: Path) -> Path:
    """Per-run mean of each sensor: histograms with the mean marked."""
    fig = new_figure(16, 7)
    axes = fig.subplots(2, 4, sharex=True).ravel()
    for ax, c in zip(axes, SENSORS):
        v = run_means[c].to_numpy()
        ax.hist(v, bins=30, color="#4c72b0", edgecolor="black", linewidth=0.3)
        ax.axvline(v.mean(), color="black", linestyle="--", linewidth=1)
        ax.set_title(f"{c} ({NAMES[int(c[-1])]}): mean {v.mean():.2f}, sd {v.std(ddof=1):.2f}")
        ax.set_xlabel("run's mean reading (free cells)")
        ax.set_ylabel("runs")
    fig.suptitle(f"Figure 2: distribution of mean sensor values across {len(run_means):,} runs")
    fig.tight_layout()
    return save_png(fig, path)


def figure_lda(info: dict, path: Path, title: str, seed: int = 0, max_points: int = 6000) -> Path:
    """LD1 x LD2 scatter coloured by action, and the weights of LD1."""
    lda, X, y = info["_lda"], info["_X"], info["_y"]
    keep = np.random.Generator(np.random.PCG64(seed)).choice(len(X), min(max_points, len(X)), replace=False)
    Z = lda.transform(X[keep])
    fig = new_figure(15, 6)
    ax1, ax2 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.2, 1]})
    cmap = __import__("matplotlib").colormaps["tab10"]
    for a in range(8):
        sel = y[keep] == a
        ax1.scatter(Z[sel, 0], Z[sel, 1] if Z.shape[1] > 1 else np.zeros(sel.sum()), s=4, alpha=0.5,
                    color=cmap(a), label=NAMES[a])
    evr = info["explained_variance_ratio"]
    ax1.set_xlabel(f"LD1 ({evr[0]:.0%} of between-class variance)")
    ax1.set_ylabel(f"LD2 ({evr[1]:.0%})" if len(evr) > 1 else "")
    ax1.legend(markerscale=4, fontsize=8, ncol=2)
    ax1.set_title(f"rows on the first two discriminants (LDA held-out accuracy {info['heldout_accuracy']:.3f})")
    names = info["feature_names"]
    w = np.array([info["ld1_weights"][n] for n in names])
    colors = ["#c44e52" if n == info["dominant_feature"] else "#4c72b0" for n in names]
    ax2.barh(names, np.abs(w), color=colors)
    ax2.invert_yaxis()
    ax2.set_xlabel("|weight on LD1| (standardised features)")
    ax2.set_title(f"dominant: {info['dominant_feature']}")
    fig.suptitle(title)
    fig.tight_layout()
    return save_png(fig, path)


# -- report -----------------------------------------------------------------------------------
def _pct(v):
    return f"{100 * v:.1f}%"


def _conflict_rows(name, c, paper=None):
    p = f"{_pct(paper)}" if paper is not None else ""
    return (f"| {name} | {c['patterns']:,} | {c['conflicting']:,} | {_pct(c['conflicting_share'])} | {p} | "
            f"{c['ties']:,} | {c['contradictions']:,} | {_pct(c['rows_in_conflicting_share'])} |")


EDA_FILES = ("eda.md", "eda.json", "fig1_distributions.png", "fig2_run_means.png", "fig3_lda_without_direction.png",
             "fig4_lda_with_direction.png")
"""The files of an EDA report (:func:`eda_report` writes them all, together)."""


def eda_report(table, out_dir, label: str = "dataset") -> dict:
    """Compute everything, write fig1..fig4 PNGs, eda.md and eda.json into ``out_dir`` (all
    together, :func:`gridnav.files.file_set`); returns the numbers (JSON-able) and the paths."""
    from ..files import file_set

    _check(table)
    out = Path(out_dir)
    with file_set(out) as tmp:
        numbers, paths = _write_eda(table, tmp, label)
    return {"numbers": numbers, "paths": {k: out / p.name for k, p in paths.items()}}


def _write_eda(table, out: Path, label: str) -> tuple[dict, dict]:
    """The report's files, written into ``out`` (the staging folder of :func:`eda_report`)."""
    conf = conflict_analysis(table)
    means = run_statistics(table)
    summary = run_summary(means)
    lda_no = lda_separability(table, "dist")
    lda_dir = lda_separability(table, "dist+dir")
    paths = {"fig1": figure1(table, out / "fig1_distributions.png"),
             "fig2": figure2(means, out / "fig2_run_means.png"),
             "fig3": figure_lda(lda_no, out / "fig3_lda_without_direction.png",
                                "Figure 3: LDA without goal direction (feature set dist)"),
             "fig4": figure_lda(lda_dir, out / "fig4_lda_with_direction.png",
                                "Figure 4: LDA with goal direction (feature set dist+dir)")}
    counts = np.bincount(np.asarray(table["action"], dtype=np.int64), minlength=8)
    skews = {c: float(pd.Series(np.asarray(table[c], dtype=np.float64)).skew())
             for c in SENSORS + ["distance_to_goal"]}
    strip = lambda d: {k: v for k, v in d.items() if not k.startswith("_")}  # noqa: E731
    numbers = {"label": label, "rows": int(len(table)), "runs": int(len(means)),
               "action_counts": {NAMES[i]: int(counts[i]) for i in range(8)},
               "skewness": skews, "conflicts": conf,
               "run_means_summary": json.loads(summary.to_json(orient="index")),
               "lda": {"without_direction": strip(lda_no), "with_direction": strip(lda_dir)}}
    qs, qd = conf["quartile"]["sensors"], conf["quartile"]["sensors+goal_direction"]
    L = [f"# Exploratory analysis: {label}", "",
         f"{len(table):,} rows from {len(means):,} runs. Regenerate with `gridnav eda --data FILE --out DIR`.", "",
         "## Figure 1: distributions", "", f"![Figure 1]({paths['fig1'].name})", "",
         "Skewness (positive: right-skewed): " + ", ".join(f"{c} {v:+.2f}" for c, v in skews.items()) + ".",
         "Actions: " + ", ".join(f"{NAMES[i]} {counts[i] / counts.sum():.1%}" for i in range(8)) + ".", "",
         "## Figure 2: run-level variability", "", f"![Figure 2]({paths['fig2'].name})", "",
         "Per-run mean of each sensor:", "", "| sensor | runs | mean | sd | min | 25% | 50% | 75% | max | skew |",
         "| --- |" + " --- |" * 9]
    for c, r in summary.iterrows():
        L.append(f"| {c} | {int(r['count']):,} | {r['mean']:.2f} | {r['std']:.2f} | {r['min']:.2f} | {r['25%']:.2f} | "
                 f"{r['50%']:.2f} | {r['75%']:.2f} | {r['max']:.2f} | {r['skew']:+.2f} |")
    L += ["", "## Label conflicts (section 4.3)", "",
          "A pattern conflicts when its rows carry more than one action. A conflict is a *tie* when every action "
          "recorded in the group is optimal for every row of the group (only the expert's tie-breaking differs), else a "
          "*contradiction*.", "",
          "| grouping | patterns | conflicting | share | paper | ties | contradictions | rows in conflicting patterns |",
          "| --- | --- | --- | --- | --- | --- | --- | --- |",
          _conflict_rows("quartile-binned sensors", qs, PAPER_CONFLICTS["sensors"]),
          _conflict_rows("quartile-binned sensors + goal_direction", qd, PAPER_CONFLICTS["sensors+goal_direction"])]
    for key, name in (("sensors", "exact sensors"), ("sensors+goal_direction", "exact sensors + goal_direction"),
                      ("dist", "exact dist (sensors + distance)"), ("dist+dir", "exact dist+dir")):
        L.append(_conflict_rows(name, conf["exact"][key]))
    L += ["", f"Paper's way: {_pct(qs['conflicting_share'])} of binned sensor patterns conflict without goal "
          f"direction (paper 31.7%, difference {100 * (qs['conflicting_share'] - 0.317):+.1f} points), "
          f"{_pct(qd['conflicting_share'])} with it (paper 8.8%, {100 * (qd['conflicting_share'] - 0.088):+.1f} points).",
          f"On exact values (sensors + goal_direction) {conf['exact']['sensors+goal_direction']['patterns']:,} patterns for "
          f"{len(table):,} rows, {_pct(conf['exact']['sensors+goal_direction']['conflicting_share'])} conflicting; with "
          f"the model features dist+dir {_pct(conf['exact']['dist+dir']['conflicting_share'])}.", "",
          "## Figures 3 and 4: separability (LDA)", "",
          f"![Figure 3]({paths['fig3'].name})", "", f"![Figure 4]({paths['fig4'].name})", "",
          "| features | LDA held-out accuracy | LD1 share | dominant feature on LD1 |", "| --- | --- | --- | --- |"]
    for info in (lda_no, lda_dir):
        L.append(f"| {info['features']} | {info['heldout_accuracy']:.3f} | {info['explained_variance_ratio'][0]:.0%} | "
                 f"{info['dominant_feature']} |")
    L += ["", f"Without goal direction LD1 is led by {lda_no['dominant_feature']}, with it by "
          f"{lda_dir['dominant_feature']}; LDA's held-out accuracy goes from {lda_no['heldout_accuracy']:.3f} to "
          f"{lda_dir['heldout_accuracy']:.3f}. The paper saw its sensor 6 lead without goal direction and goal "
          "direction lead with it (its code read sensors in an order transposed from its actions; ours do not).", ""]
    paths["md"] = out / "eda.md"
    paths["md"].write_text("\n".join(L))
    paths["json"] = out / "eda.json"
    paths["json"].write_text(json.dumps(numbers, indent=1) + "\n")
    return numbers, paths
