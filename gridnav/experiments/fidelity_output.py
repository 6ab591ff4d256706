"""The fidelity report's files: report.md, figures.csv, confusion.csv, fidelity.json and the
PNG plots, rendered from a summary dict (:meth:`FidelityResult.summary`)."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from gridnav.directions import NAMES
from gridnav.files import AtomicFile, file_set, jsonable

from .fidelity_samples import CAUSES, KINDS, RULES, SAMPLE_SETS


def figures_table(summary: dict) -> pd.DataFrame:
    """The figures as a long table: section, samples, group, metric, value."""
    rows = []
    for s in SAMPLE_SETS:
        for group, st in summary["agreement"][s].items():
            for metric in ("n", "agreement", "rounded_agreement", "mean_abs_diff", "mean_diff"):
                rows.append(("sensor", s, group, metric, st[metric]))
        for kind in KINDS:
            for cause, count in summary["causes"][s][kind].items():
                rows.append(("cause", s, kind, cause, count))
    for rule in RULES:
        rows.append(("expert", "", rule, "completion", summary["expert_completion"][rule]))
        for metric, v in summary["expert"][rule].items():
            rows.append(("expert", "", rule, metric, v))
    for rule, d in summary.get("dynamics", {}).items():
        for metric, v in d.items():
            rows.append(("dynamics", "", rule, metric, v))
    for metric, v in summary["labels"].items():
        rows.append(("labels", "", "free vs no-corner-cut", metric, v))
    for policy, settings in ((summary.get("closed_loop") or {}).get("policies") or {}).items():
        for setting, figures in settings.items():
            for metric, v in figures.items():
                rows.append(("closed loop", setting, policy, metric, v))
    df = pd.DataFrame(rows, columns=["section", "samples", "group", "metric", "value"])
    df["value"] = pd.Series([r[4] for r in rows], dtype=object)  # counts stay integers in the CSV
    return df


def confusion_table(summary: dict) -> pd.DataFrame:
    """Long table of the confusion counts: samples, kind, grid_reading, physics_reading, count
    (the last reading stands for '>= max_reading')."""
    rows = []
    for s in SAMPLE_SETS:
        for kind in KINDS:
            m = np.asarray(summary["confusion"][s][kind])
            for gi in range(m.shape[0]):
                for pi in range(m.shape[1]):
                    if m[gi, pi]:
                        rows.append((s, kind, gi, pi, int(m[gi, pi])))
    return pd.DataFrame(rows, columns=["samples", "kind", "grid_reading", "physics_reading", "count"])


def _pct(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.2f}%"


def markdown_report(summary: dict) -> str:
    """The report as markdown."""
    lines = ["# Grid vs physics fidelity", ""]
    lines += _setup_lines(summary)
    lines += _headline_lines(summary)
    lines += _sensor_lines(summary)
    lines += _cause_lines(summary)
    lines += _confusion_lines(summary)
    lines += _expert_lines(summary)
    lines += _dynamics_lines(summary)
    lines += closed_loop_lines(summary.get("closed_loop"))
    lines += _label_lines(summary)
    lines += _files_lines()
    return "\n".join(lines)


def _setup_lines(summary: dict) -> list[str]:
    """The source and physics setup paragraphs."""
    src = summary["source"]
    p = summary["physics"]
    what = src.get("label") or src.get("kind", "?")
    return [f"Source: {what}; {summary['runs']} runs, {summary['states']} labelled states, "
            f"{summary['trajectory_samples']} trajectory samples ({summary['samples_per_move']} per arrived move), "
            f"seed {summary['seed']}.",
            f"Physics: a dynamic body of radius {p['agent_radius']:g} and mass {p.get('mass', float('nan')):g}, "
            f"friction {p.get('friction', float('nan')):g}; dt {p['dt']:g} s x {p['substeps']} sub-steps, "
            f"max speed {p['max_speed']:g} cells/s, max acceleration {p.get('max_accel', float('nan')):g} "
            f"cells/s^2; sensor range "
            f"{'unlimited' if p['sensor_range'] is None else format(p['sensor_range'], 'g')}, "
            f"ray radius {p['ray_radius']:g}; noise std: sensors {p['sensor_noise_std']:g} cells, "
            f"speed {p.get('speed_noise_std', 0.0):g}, heading {p.get('heading_noise_std', 0.0):g} rad."]


def _headline_lines(summary: dict) -> list[str]:
    """The headline section: agreement table, expert completion and changed labels."""
    ec = summary["expert_completion"]
    lab = summary["labels"]
    return ["", "## Headline", "", "| | axis rays | diagonal rays |", "| --- | --- | --- |",
            f"| exact agreement at labelled states | {_pct(summary['axis_agreement'])} | {_pct(summary['diagonal_agreement'])} |",
            f"| exact agreement along trajectories | {_pct(summary['trajectory_axis_agreement'])} | "
            f"{_pct(summary['trajectory_diagonal_agreement'])} |", "",
            f"Expert collision-free completion in physics: free {_pct(ec['free'])}, "
            f"no-corner-cut {_pct(ec['no-corner-cut'])}.",
            f"Labels of the free expert that are not optimal under no-corner-cut: {lab['changed']} of "
            f"{lab['rows']} ({_pct(lab['changed_fraction'])}); {lab['illegal']} of them are squeezes that collide.",
            ""]


def _sensor_lines(summary: dict) -> list[str]:
    """One sensor agreement table per sample set, by ray direction."""
    lines = []
    for s in SAMPLE_SETS:
        title = "labelled states (cell centres)" if s == "states" else "trajectory samples (between centres)"
        lines += [f"## Sensors at {title}", "",
                  "| direction | n | exact agreement | agreement after rounding | mean abs diff | mean diff (physics - grid) |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for group in (*NAMES, "axis", "diagonal", "all"):
            st = summary["agreement"][s][group]
            lines.append(f"| {group} | {st['n']} | {_pct(st['agreement'])} | {_pct(st['rounded_agreement'])} | "
                         f"{st['mean_abs_diff']:.4f} | {st['mean_diff']:+.4f} |")
        lines.append("")
    return lines


def _cause_lines(summary: dict) -> list[str]:
    """The table of disagreement causes by sample set and ray kind."""
    lines = ["## Causes of disagreement", "", "| samples | kind | " + " | ".join(CAUSES) + " |",
             "|" + " --- |" * (2 + len(CAUSES))]
    for s in SAMPLE_SETS:
        for kind in KINDS:
            c = summary["causes"][s][kind]
            lines.append(f"| {s} | {kind} | " + " | ".join(str(c[x]) for x in CAUSES) + " |")
    return lines


def _confusion_lines(summary: dict) -> list[str]:
    """The reading confusion matrix of diagonal rays at labelled states."""
    k = len(summary["confusion"]["states"]["diagonal"]) - 1
    lines = ["", f"## Reading confusion, diagonal rays at labelled states (rows grid, columns physics; {k} = '>= {k}')", "",
             "| grid \\ physics | " + " | ".join(str(j) for j in range(k + 1)) + " |", "|" + " --- |" * (k + 2)]
    for gi, row in enumerate(summary["confusion"]["states"]["diagonal"]):
        lines.append(f"| {gi} | " + " | ".join(str(v) for v in row) + " |")
    return lines


def _expert_lines(summary: dict) -> list[str]:
    """The expert replay table, one row per diagonal rule."""
    ec = summary["expert_completion"]
    lines = ["", "## The expert in physics", "",
             "| rule | episodes | completed | completion | no path | moves | collisions | squeeze collisions | timeouts | unexpected |",
             "|" + " --- |" * 10]
    for rule in RULES:
        e = summary["expert"][rule]
        lines.append(f"| {rule} | {e['episodes']} | {e['completed']} | {_pct(ec[rule])} | {e['no_path']} | {e['moves']} | "
                     f"{e['collisions']} | {e['squeeze_collisions']} | {e['timeouts']} | {e['unexpected']} |")
    lines += ["", "Completion = episodes whose every move arrived / episodes with a path under the rule. A replay "
              "stops at its first failed move. 'unexpected' counts failures that are not squeezes plus squeezes "
              "that arrived (0 when the physics matches the no-corner-cut rule).", ""]
    return lines


def _dynamics_lines(summary: dict) -> list[str]:
    """The expert's dynamics table (empty when the summary has none)."""
    dyn = summary.get("dynamics", {})
    if not dyn:
        return []
    p = summary["physics"]
    lines = ["## Dynamics of the expert in physics", "",
             f"The agent is a dynamic body (mass {p.get('mass', float('nan')):g}, max acceleration "
             f"{p.get('max_accel', float('nan')):g} cells/s^2); a move arrives when it settles within "
             f"{p.get('settle_tolerance', float('nan')):g} cells of the target centre.", "",
             "| rule | episodes | success | SPL | s per axis move | s per diagonal move | overshoot mean / max | "
             "settling error mean / max | contacts per episode |", "|" + " --- |" * 9]
    for rule in RULES:
        d = dyn[rule]
        lines.append(f"| {rule} | {d['episodes']} | {_pct(d['success'])} | {d['spl']:.4f} | "
                     f"{d['time_per_move_axis']:.3f} | {d['time_per_move_diagonal']:.3f} | "
                     f"{d['overshoot_mean']:.4f} / {d['overshoot_max']:.4f} | "
                     f"{d['settle_error_mean']:.4f} / {d['settle_error_max']:.4f} | {d['contacts_per_episode']:.3f} |")
    lines += ["", "SPL = success x optimal length / max(travelled, optimal), travelled along the continuous "
              "trajectory (the returns after a collision included). Overshoot and settling error are in cells, "
              "over arrived moves; times in simulated seconds.", ""]
    return lines


def _label_lines(summary: dict) -> list[str]:
    """The table of free vs no-corner-cut label differences."""
    lab = summary["labels"]
    return ["## Labels: free vs no-corner-cut", "",
            "| figure | value |", "| --- | --- |",
            f"| labelled states of the free expert | {lab['rows']} |",
            f"| label not optimal under no-corner-cut | {lab['changed']} ({_pct(lab['changed_fraction'])}) |",
            f"| label is a squeeze (collides in physics) | {lab['illegal']} |",
            f"| (cell, move) of the free path absent from the no-corner-cut path | {lab['path_rows_changed']} |",
            f"| runs whose no-corner-cut path differs | {lab['runs_path_changed']} of {lab['runs']} |",
            f"| runs with no no-corner-cut path | {lab['runs_no_path_no_corner_cut']} |",
            ""]


def _files_lines() -> list[str]:
    """The closing list of the report's files."""
    return ["## Files", "",
            "`figures.csv` (every figure above, long format), `confusion.csv` (all four confusion matrices), "
            "`fidelity.json`, `agreement.png`, `causes.png`, `confusion.png`, `expert.png`.", ""]


def closed_loop_lines(cl: dict | None) -> list[str]:
    """The closed-loop section (empty when the study did not run)."""
    if not cl:
        return []
    c = cl["config"]
    settings = ("grid", "physics", "physics+noise")
    lines = ["## Closed loop: policies trained on the grid, run in dynamic physics", "",
             f"Models fitted on {cl['train_rows']} labelled states ({c['train_runs']} runs, no-corner-cut, features "
             f"{c['features']}, seed {cl['seed']}), run in the same {c['worlds']} fresh worlds under each setting. "
             f"physics+noise adds sensor noise std {c['sensor_noise_std']:g} cells, speed noise std "
             f"{c['speed_noise_std']:g} (relative) and heading noise std {c['heading_noise_std']:g} rad.", "",
             "| policy | " + " | ".join(f"success {s}" for s in settings) + " | "
             + " | ".join(f"SPL {s}" for s in settings) + " | " + " | ".join(f"collisions {s}" for s in settings) + " |",
             "|" + " --- |" * 10]
    for policy, row in cl["policies"].items():
        lines.append(f"| {policy} | " + " | ".join(_pct(row[s]["success_rate"]) for s in settings) + " | "
                     + " | ".join(f"{row[s]['spl']:.3f}" for s in settings) + " | "
                     + " | ".join(_pct(row[s]["collision_rate"]) for s in settings) + " |")
    lines += ["", "Success, SPL and collisions are over episodes (an episode ends at its first collision); "
              "the expert plans under no-corner-cut on every backend.", ""]
    return lines


def _figures(summary: dict) -> dict[str, bytes]:
    """The PNG plots, drawn headless (matplotlib's Agg canvas, no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def png(fig) -> bytes:
        FigureCanvasAgg(fig)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        return buf.getvalue()

    out = {}
    # fixed margins: constrained layout would double the drawing time
    fig = Figure(figsize=(8, 3.6))
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.1, top=0.95, wspace=0.3)
    ax = fig.add_subplot(1, 2, 1)
    x = np.arange(8)
    for j, s in enumerate(SAMPLE_SETS):
        ax.bar(x + (j - 0.5) * 0.4, [summary["agreement"][s][nm]["agreement"] for nm in NAMES], 0.4, label=s)
    ax.set_xticks(x, NAMES)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("exact agreement")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(1, 2, 2)
    for j, s in enumerate(SAMPLE_SETS):
        ax.bar(x + (j - 0.5) * 0.4, [summary["agreement"][s][nm]["mean_abs_diff"] for nm in NAMES], 0.4, label=s)
    ax.set_xticks(x, NAMES)
    ax.set_ylabel("mean |physics - grid| (cells)")
    out["agreement.png"] = png(fig)

    fig = Figure(figsize=(8, 3.6))
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.15, top=0.95)
    ax = fig.add_subplot(1, 1, 1)
    labels = [f"{s}\n{k}" for s in SAMPLE_SETS for k in KINDS]
    bottom = np.zeros(len(labels))
    for cause in CAUSES:
        v = np.array([summary["causes"][s][k][cause] for s in SAMPLE_SETS for k in KINDS], dtype=float)
        ax.bar(labels, v, bottom=bottom, label=cause)
        bottom += v
    ax.set_ylabel("disagreeing readings")
    ax.legend(fontsize=8)
    out["causes.png"] = png(fig)

    fig = Figure(figsize=(8, 7))
    fig.subplots_adjust(left=0.07, right=0.97, bottom=0.07, top=0.95, wspace=0.3, hspace=0.35)
    for j, (s, k) in enumerate([(s, k) for s in SAMPLE_SETS for k in KINDS]):
        ax = fig.add_subplot(2, 2, j + 1)
        m = np.asarray(summary["confusion"][s][k], dtype=float)
        im = ax.imshow(np.log10(1 + m), origin="lower", cmap="viridis")
        ax.set_title(f"{s}, {k}", fontsize=9)
        ax.set_xlabel("physics reading (rounded)")
        ax.set_ylabel("grid reading")
        fig.colorbar(im, ax=ax, label="log10(1 + count)")
    out["confusion.png"] = png(fig)

    fig = Figure(figsize=(5, 3.4))
    fig.subplots_adjust(left=0.14, right=0.97, bottom=0.1, top=0.9)
    ax = fig.add_subplot(1, 1, 1)
    rates = [summary["expert_completion"][r] for r in RULES]
    ax.bar(RULES, [0 if math.isnan(v) else v for v in rates], color=["tab:red", "tab:green"])
    for i, v in enumerate(rates):
        ax.text(i, (0 if math.isnan(v) else v) + 0.02, _pct(v), ha="center")
    ax.set_ylim(0, 1.15)
    ax.set_ylabel("collision-free completion")
    ax.set_title("A* expert replayed in physics", fontsize=9)
    out["expert.png"] = png(fig)
    return out


REPORT_FILES = ("report.md", "figures.csv", "confusion.csv", "fidelity.json", "agreement.png", "causes.png",
                "confusion.png", "expert.png")
"""The files of a fidelity report (:func:`write_report` writes them all, together)."""


def write_report(result, out_dir, json_path=None, summary: dict | None = None) -> list[Path]:
    """Write report.md, figures.csv, confusion.csv, fidelity.json and the PNGs into
    ``out_dir``, all together (:func:`gridnav.files.file_set`; and the JSON also to
    ``json_path``, through a temporary renamed into place). Returns the paths written."""
    out_dir = Path(out_dir)
    summary = result.summary() if summary is None else summary
    text = json.dumps(jsonable(summary), indent=2).encode()
    files = {
        "report.md": markdown_report(summary).encode(),
        "figures.csv": figures_table(summary).to_csv(index=False).encode(),
        "confusion.csv": confusion_table(summary).to_csv(index=False).encode(),
        "fidelity.json": text,
        **_figures(summary),
    }
    with file_set(out_dir) as tmp:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
    written = [out_dir / name for name in files]
    if json_path is not None:
        with AtomicFile(json_path) as tmp:
            tmp.write_bytes(text)
        written.append(Path(json_path))
    return written

