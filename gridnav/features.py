"""Feature sets: which columns of a dataset (or of live observations) a model sees.

``dist`` is the paper's first set (8 sensors + distance_to_goal), ``dist+dir`` adds
goal_direction (radians, clockwise from north), ``dist+dir-sincos`` replaces the angle by its
sine and cosine, which removes the jump at north. :data:`FEATURE_SETS` lists them with the 8
rays; with 16 or 32 rays (:mod:`gridnav.sensors`) a set's sensor columns are sensor_0 ..
sensor_{n-1} (:func:`feature_columns`), the rest unchanged, and the ray count of a table is
read from its columns.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError, DatasetError, FeatureSetMismatchError
from .sensors import check_rays, sensor_columns, table_rays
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


def feature_columns(name: str, rays: int = 8) -> list[str]:
    """The columns of feature set ``name`` with ``rays`` sensors (8: :data:`FEATURE_SETS`)."""
    names = check_feature_set(name)
    if check_rays(rays) == 8:
        return names
    return sensor_columns(rays) + [c for c in names if not c.startswith("sensor_")]


def rays_of(names) -> int:
    """The ray count of a list of feature columns (how many sensor_* it holds)."""
    return sum(1 for c in names if c.startswith("sensor_"))


def feature_matrix(table, name: str, rays: int | None = None) -> np.ndarray:
    """(N, F) float64 matrix of feature set ``name`` from a DataFrame or a dict of columns
    holding sensor_0..sensor_{n-1} (n = 8, 16 or 32, read from the table), distance_to_goal and
    goal_direction. ``rays``: the ray count the caller expects (a model's); a table with another
    count is refused (FeatureSetMismatchError), never silently cut."""
    needed = NEEDED_COLUMNS + [c for c in check_feature_set(name) if c.startswith("map_")]  # egomap's own
    missing = [c for c in needed if c not in table]
    if missing:
        raise DatasetError(f"data: missing columns needed by feature set {name!r}: {', '.join(missing)}")
    try:
        n = table_rays(table)
    except ConfigError:
        raise DatasetError("data: its sensor columns are not sensor_0 .. sensor_{n-1} for n = 8, 16 or 32") from None
    if rays is not None and n != rays:
        raise FeatureSetMismatchError(f"data: the observations hold {n} rays, but the model takes {rays}")
    names = feature_columns(name, n)
    cols = []
    for c in names:
        if c == "goal_direction_sin":
            cols.append(np.sin(np.asarray(table["goal_direction"], dtype=np.float64)))
        elif c == "goal_direction_cos":
            cols.append(np.cos(np.asarray(table["goal_direction"], dtype=np.float64)))
        else:
            cols.append(np.asarray(table[c], dtype=np.float64))
    return np.column_stack(cols)
