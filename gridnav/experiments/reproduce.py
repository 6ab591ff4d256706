"""The paper's Tables 3 and 4, reproduced under its protocol and scored honestly beside it: the
names the CLI (``gridnav reproduce``) and the tests use, gathered from the modules that hold them.

- :mod:`gridnav.experiments.paper`: the paper's published numbers and Table 3's columns.
- :mod:`gridnav.experiments.jobs`: cached datasets and the job runner (worker processes).
- :mod:`gridnav.experiments.table3` / :mod:`gridnav.experiments.table4`: each table's runner,
  report (markdown, CSV, JSON, chart) and, for Table 4, the paper's conclusions checked.
- :mod:`gridnav.experiments.report`: what both reports share; their prose lives in
  ``reproduce_text.md`` beside it.
"""

from __future__ import annotations

from ..models import MODEL_NAMES, PAPER_NAMES, SCALED, check_model_name
from .jobs import ProgressFn, cached_dataset, run_jobs, tie_statistics
from .paper import (PAPER_ROWS, PAPER_TABLE3, PAPER_TABLE4, SEED, TABLE3_COLUMNS, TABLE4_COLUMN, TOLERANCE,
                    Column)
from .report import merge_results
from .table3 import run_table3, table3_chart, table3_markdown, table3_rows, write_table3
from .table4 import (OVERFIT_CHECK, run_table4, table4_chart, table4_checks, table4_markdown, table4_noise,
                     write_table4)

REPORT_FILES = tuple(f"table{t}.{ext}" for t in (3, 4) for ext in ("md", "csv", "json", "png"))
"""The files of the reproduction's report folder (:func:`write_table3` and :func:`write_table4`
write their table's four together; both tables share the folder)."""

__all__ = ["REPORT_FILES", "MODEL_NAMES", "PAPER_NAMES", "SCALED", "check_model_name", "ProgressFn", "cached_dataset", "run_jobs",
           "tie_statistics", "Column", "PAPER_ROWS", "PAPER_TABLE3", "PAPER_TABLE4", "SEED", "TABLE3_COLUMNS",
           "TABLE4_COLUMN", "TOLERANCE", "merge_results", "run_table3", "table3_chart", "table3_markdown",
           "table3_rows", "write_table3", "OVERFIT_CHECK", "run_table4", "table4_chart", "table4_checks",
           "table4_markdown", "table4_noise", "write_table4"]
