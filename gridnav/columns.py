"""The columns of a dataset file: their names, dtypes and ranges, for 8, 16 or 32 rays.

One row per expert step (see :mod:`gridnav.dataset`): the paper's Table 1 columns plus
``optimal_actions``. With 8 rays the sensors are int16 free-cell counts; with 16 or 32 rays
(:mod:`gridnav.sensors`) they are float64 readings, sensor_0 .. sensor_{n-1}.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, DatasetError
from .sensors import check_rays, sensor_columns, table_rays
from .validate import MAX_RUNS, MAX_SIZE

SENSOR_COLUMNS = [f"sensor_{i}" for i in range(8)]
PAPER_COLUMNS = ["timestamp", "run_id", "position_x", "position_y", *SENSOR_COLUMNS,
                 "distance_to_goal", "goal_direction", "action"]
COLUMNS = PAPER_COLUMNS + ["optimal_actions"]
DTYPES = {"timestamp": "int64", "run_id": "int64", "position_x": "int16", "position_y": "int16",
          **{c: "int16" for c in SENSOR_COLUMNS}, "distance_to_goal": "float64",
          "goal_direction": "float64", "action": "int8", "optimal_actions": "uint8"}


@dataclass(frozen=True)
class ColumnRule:
    """What a dataset file may hold in one column: its dtype after loading and its closed range
    [lo, hi]. ``hi`` is a number or a bound that depends on the file's grid: ``size-1`` (a cell
    index or a count of cells, ``size`` from the metadata, else MAX_SIZE), ``diagonal``
    ((size-1)*sqrt(2), in cells), ``runs-1`` (a run index) or ``2pi`` (radians, open)."""

    dtype: str
    lo: float
    hi: float | str

    def bounds(self, size: int = MAX_SIZE, runs: int = MAX_RUNS) -> tuple[float, float, bool]:
        """(lo, hi, hi_open) for a file of grid side ``size`` with ``runs`` runs."""
        hi = {"size-1": size - 1, "diagonal": (size - 1) * 2**0.5, "runs-1": runs - 1,
              "2pi": 2 * np.pi}.get(self.hi, self.hi) if isinstance(self.hi, str) else self.hi
        return self.lo, hi, self.hi == "2pi"


COLUMN_RULES: dict[str, ColumnRule] = {
    "timestamp": ColumnRule("int64", 0, 2**62), "run_id": ColumnRule("int64", 0, "runs-1"),
    "position_x": ColumnRule("int16", 0, "size-1"), "position_y": ColumnRule("int16", 0, "size-1"),
    **{c: ColumnRule("int16", 0, "size-1") for c in SENSOR_COLUMNS},
    "distance_to_goal": ColumnRule("float64", 0.0, "diagonal"), "goal_direction": ColumnRule("float64", 0.0, "2pi"),
    "action": ColumnRule("int8", 0, 7), "optimal_actions": ColumnRule("uint8", 0, 255),
}
"""Column -> dtype and range, checked by :func:`load_dataset` on the raw values before any cast
(also: sensor i reaches no further than the grid's edge from the position, the action's bit is
set in optimal_actions, and the goal that distance and direction point to is inside the grid)."""
assert {c: r.dtype for c, r in COLUMN_RULES.items()} == DTYPES
FLOAT_SENSOR = ColumnRule("float64", 0.0, "size-1")
"""The rule of sensor_j in a 16- or 32-ray file: a float64 reading (gridnav.sensors), at most
the cells to the edge along the ray's dominant axis (checked per row against the ray's exact
edge bound by the loader)."""


def columns(rays: int = 8) -> list[str]:
    """:data:`COLUMNS` of a ``rays``-ray dataset (sensor_0 .. sensor_{rays-1})."""
    i = COLUMNS.index("sensor_0")
    return COLUMNS[:i] + sensor_columns(rays) + COLUMNS[i + 8:]


def column_rules(rays: int = 8) -> dict[str, ColumnRule]:
    """:data:`COLUMN_RULES` of a ``rays``-ray dataset: 8 rays int16 counts, 16 or 32 float64."""
    if check_rays(rays) == 8:
        return COLUMN_RULES
    return {c: FLOAT_SENSOR if c.startswith("sensor_") else COLUMN_RULES[c] for c in columns(rays)}


def dtypes(rays: int = 8) -> dict[str, str]:
    """:data:`DTYPES` of a ``rays``-ray dataset."""
    return {c: r.dtype for c, r in column_rules(rays).items()}


def frame_rays(df) -> int:
    """The ray count of a dataset frame: its sensor_0, sensor_1, ... columns (8 when it has none,
    so a frame without sensors is refused for its missing columns)."""
    if "sensor_0" not in df:
        return 8
    try:
        return table_rays(df)
    except ConfigError as exc:
        raise DatasetError(f"dataset: its sensor columns are not sensor_0 .. sensor_{{8, 16 or 32}} - 1 ({exc})") from None
