"""Feature sets: which columns of a dataset (or of live observations) a model sees.

``dist`` is the paper's first set (8 sensors + distance_to_goal), ``dist+dir`` adds
goal_direction (radians, clockwise from north), ``dist+dir-sincos`` replaces the angle by its
sine and cosine, which removes the jump at north.
"""

from __future__ import annotations

import numpy as np

from .errors import DatasetError
from .validate import check_choice

SENSORS = [f"sensor_{i}" for i in range(8)]
FEATURE_SETS: dict[str, list[str]] = {
    "dist": SENSORS + ["distance_to_goal"],
    "dist+dir": SENSORS + ["distance_to_goal", "goal_direction"],
    "dist+dir-sincos": SENSORS + ["distance_to_goal", "goal_direction_sin", "goal_direction_cos"],
    # the robot's own 11 x 11 egocentric map (gridnav.mapfeatures): needs the map_* columns it computes
    "egomap": SENSORS + ["distance_to_goal", "goal_direction_sin", "goal_direction_cos"]
    + [f"map_{c}_{k}" for c in ("free", "blocked") for k in range(121)],
}
"""Feature set name -> the columns of its matrix, in order."""

NEEDED_COLUMNS = SENSORS + ["distance_to_goal", "goal_direction"]


def check_feature_set(name: str) -> list[str]:
    """The feature names of set ``name``; ConfigError listing the known sets otherwise."""
    return FEATURE_SETS[check_choice("features", name, FEATURE_SETS)]


def feature_matrix(table, name: str) -> np.ndarray:
    """(N, F) float64 matrix of feature set ``name`` from a DataFrame or a dict of columns
    holding sensor_0..sensor_7, distance_to_goal and goal_direction."""
    names = check_feature_set(name)
    missing = [c for c in NEEDED_COLUMNS if c not in table]
    if missing:
        raise DatasetError(f"data: missing columns needed by feature set {name!r}: {', '.join(missing)}")
    cols = []
    for c in names:
        if c == "goal_direction_sin":
            cols.append(np.sin(np.asarray(table["goal_direction"], dtype=np.float64)))
        elif c == "goal_direction_cos":
            cols.append(np.cos(np.asarray(table["goal_direction"], dtype=np.float64)))
        else:
            cols.append(np.asarray(table[c], dtype=np.float64))
    return np.column_stack(cols)
