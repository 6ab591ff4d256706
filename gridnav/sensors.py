"""Grid range sensors and goal features, vectorised over many positions.

Sensor ``i`` (direction order of :mod:`gridnav.directions`) is the number of free cells from the
agent's cell along direction ``i`` before the first blocked cell or the world's edge: 0 when the
neighbouring cell is blocked or outside. Distances are in cells, angles in radians.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .directions import DX, DY

_DX = DX.copy()
_DY = DY.copy()


@njit(cache=True)
def ray_counts(occ, xs, ys, out):
    """Fill ``out[k, i]`` with the free-cell count from (xs[k], ys[k]) along direction i."""
    h, w = occ.shape
    for k in range(xs.shape[0]):
        x0 = xs[k]
        y0 = ys[k]
        for i in range(8):
            dx = _DX[i]
            dy = _DY[i]
            x = x0 + dx
            y = y0 + dy
            n = 0
            while 0 <= x < w and 0 <= y < h and not occ[y, x]:
                n += 1
                x += dx
                y += dy
            out[k, i] = n


def _as_positions(positions) -> np.ndarray:
    pos = np.asarray(positions)
    if pos.ndim == 1 and pos.shape == (2,):
        pos = pos[None, :]
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"positions: expected shape (N, 2) of (x, y) cells, got {pos.shape}")
    if not np.issubdtype(pos.dtype, np.integer):
        raise ValueError(f"positions: expected integer cells, got dtype {pos.dtype}")
    return pos.astype(np.int64, copy=False)


def grid_sensors(occupancy: np.ndarray, positions) -> np.ndarray:
    """The 8 grid sensor readings at each (x, y) cell of ``positions`` -> (N, 8) int64.

    ``occupancy`` is indexed ``[y, x]`` (True = blocked); positions must lie inside it.
    """
    occ = np.ascontiguousarray(occupancy, dtype=np.bool_)
    pos = _as_positions(positions)
    h, w = occ.shape
    if len(pos) and (pos.min() < 0 or pos[:, 0].max() >= w or pos[:, 1].max() >= h):
        raise ValueError(f"positions: every (x, y) must lie inside the {w}x{h} grid")
    out = np.empty((len(pos), 8), dtype=np.int64)
    ray_counts(occ, np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1]), out)
    return out


def goal_features(x, y, goal_x, goal_y) -> tuple[np.ndarray, np.ndarray]:
    """The goal features of agents on cells (x, y) with goals on cells (goal_x, goal_y) (arrays
    or scalars, broadcast): (distance_to_goal, goal_direction), both float64. The distance is
    Euclidean between cell centres, in cells; the direction the bearing to the goal in radians
    clockwise from north, in [0, 2*pi). The one place these features are computed: datasets,
    DAgger labels and live observations all call it."""
    dx = np.asarray(goal_x, dtype=np.float64) - np.asarray(x, dtype=np.float64)
    dy = np.asarray(goal_y, dtype=np.float64) - np.asarray(y, dtype=np.float64)
    return np.hypot(dx, dy), bearing(dx, dy)


def distance_to_goal(positions, goal) -> np.ndarray:
    """Euclidean distance between cell centres, in cells -> (N,) float64."""
    pos = _as_positions(positions)
    return goal_features(pos[:, 0], pos[:, 1], goal[0], goal[1])[0]


def goal_direction(positions, goal) -> np.ndarray:
    """Bearing from each position to the goal, radians clockwise from north, in [0, 2*pi)."""
    pos = _as_positions(positions)
    return goal_features(pos[:, 0], pos[:, 1], goal[0], goal[1])[1]


def bearing(dx, dy) -> np.ndarray:
    """Clockwise-from-north angle of the vector (dx, dy), in [0, 2*pi)."""
    a = np.arctan2(np.asarray(dx, dtype=np.float64), np.asarray(dy, dtype=np.float64))
    a = np.where(a < 0.0, a + 2.0 * math.pi, a)
    return np.where(a >= 2.0 * math.pi, 0.0, a)
