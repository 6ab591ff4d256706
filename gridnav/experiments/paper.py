"""The paper's published numbers (Tables 2, 3 and 4) and the columns of its Table 3.

Source: the paper's text (``/work/shared/paper/learning-based-navigation.txt`` in the project's
workspace); ``tests/test_experiments.py`` parses that text independently and checks these.
"""

from __future__ import annotations

from dataclasses import dataclass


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
"""A cell of ours within this of the paper's counts as reproduced (absolute accuracy)."""
SEED = 42
"""The paper's split and model seed."""
