"""What the Table 3 and Table 4 reports share: number formatting, CSV text, merging a new run
into an earlier result, the run log, and the report prose (kept in ``reproduce_text.md``, a
package data file, apart from the code that fills in the measured values)."""

from __future__ import annotations

import csv
import io
import json
import math
import re
from functools import lru_cache
from importlib import resources


@lru_cache(maxsize=1)
def _blocks() -> dict[str, str]:
    raw = resources.files(__package__).joinpath("reproduce_text.md").read_text(encoding="utf-8")
    out, key, buf = {}, None, []
    for line in raw.splitlines() + ["<!-- end -->"]:
        m = re.fullmatch(r"<!-- (\S+) -->", line.strip())
        if m:
            if key is not None:
                out[key] = " ".join(x.strip() for x in buf if x.strip())
            key, buf = m.group(1), []
        elif key is not None:
            buf.append(line)
    return out


def text(key: str, **values) -> str:
    """The prose block ``key`` of ``reproduce_text.md`` as one line, with ``{name}`` fields filled
    from ``values`` (str.format rules)."""
    return _blocks()[key].format(**values)


def fmt(v, digits=3) -> str:
    """``v`` with ``digits`` decimals, or "n/a" for None or NaN."""
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"



def csv_text(rows: list[dict]) -> str:
    """``rows`` (dicts with the same keys) as CSV text; None becomes an empty field."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()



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
    old_log = log_of(old)
    merged["run_log"] = old_log + new.get("run_log", [])
    return merged



def log_of(result: dict) -> list[dict]:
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


def runs_table(log: list[dict]) -> list[str]:
    """The run log as markdown table lines."""
    L = ["| run | jobs | wall s | CPU s (fits + predictions) | workers / CPUs | load average at start -> end |",
         "| --- | --- | --- | --- | --- | --- |"]
    for e in log:
        L.append(f"| {e['what']} | {e['jobs'] if e['jobs'] is not None else 'n/a'} | {fmt(e['wall_seconds'], 0)} | "
                 f"{fmt(e['cpu_seconds'], 0)} | "
                 f"{e['workers']} / {e['cpus']} | {e['load_average_at_start']} -> {e['load_average_at_end']} |")
    return L

