"""What the commands write for people: markdown tables of closed-loop metrics, a dataset's
summary, the texts of the evaluate, dagger and demo reports, and the DAgger plot."""

from __future__ import annotations

from pathlib import Path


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


def metrics_table(rows: dict[str, dict]) -> str:
    """A markdown table of summaries (``gridnav.evaluate.summarize``), one row per label."""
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


def results_tables(rows: dict[str, dict]) -> str:
    """The metrics table and the deviation table, a blank line between."""
    return metrics_table(rows) + "\n\n" + deviation_table(rows)


def loop_rule(window) -> str:
    """One line saying which loop rule the episodes ran under (a summary's ``loop_window``)."""
    if window == 0:
        return ("Loop rule: off (a policy with memory, or --loop-window 0): only the step cap ends "
                "an episode that wanders.")
    return (f"Loop rule: a memoryless policy re-entering one of its last {window} cells ends the "
            "episode as a loop.")


def evaluation_report(tables: str, worlds: int, walls: int, seed: int) -> str:
    """The markdown file of `gridnav evaluate --out`."""
    return f"# Closed-loop evaluation\n\n{worlds} worlds, walls {walls}, seed {seed}\n\n{tables}\n"


def demo_results(rows: dict[str, dict]) -> str:
    """The demo's results.md."""
    return f"# gridnav demo\n\n{metrics_table(rows)}\n\n{deviation_table(rows)}\n"


def dagger_report(rows: list[dict], full: dict | None, model: str, features: str, backend: str) -> str:
    """The markdown file of `gridnav dagger`: one row per iteration (and full coverage), the plot."""
    table = ["| iteration | beta | rows | success | SPL | collision |", "| --- | --- | --- | --- | --- | --- |"]
    table += [f"| {r['iteration']} | {r['beta']:.3f} | {r['rows']} | {r['success_rate']:.3f} | {r['spl']:.3f} | "
              f"{r['collision_rate']:.3f} |" for r in rows]
    if full:
        table.append(f"| full coverage | - | {full['rows']} | {full['success_rate']:.3f} | {full['spl']:.3f} | "
                     f"{full['collision_rate']:.3f} |")
    return (f"# DAgger: {model}, {features}, {backend}\n\n" + "\n".join(table)
            + "\n\n![success vs iteration](success.png)\n")


def write_dagger_report(folder: Path, result: dict, report: str) -> None:
    """metrics.json (``result``), success.png and report.md (``report``) of `gridnav dagger`
    into ``folder``, all together (:func:`gridnav.files.file_set`)."""
    import json

    from ..files import file_set

    with file_set(folder) as tmp:
        (tmp / "metrics.json").write_text(json.dumps(result, indent=2))
        plot_dagger(result["iterations"], result["full_coverage"], tmp / "success.png")
        (tmp / "report.md").write_text(report)


def plot_dagger(rows: list[dict], full: dict | None, path: Path) -> None:
    """Success rate (95% CI band) per DAgger iteration, the full-coverage line, as a PNG."""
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
