"""The 8 moves of the grid: the one source of truth for index <-> (dx, dy) <-> name.

Index order is N, NE, E, SE, S, SW, W, NW (clockwise from north). Action ``i`` and
sensor ``i`` look the same way. ``x`` points east and ``y`` north, in cells.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .validate import check_choice

NAMES: tuple[str, ...] = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
"""Direction names by index."""

DX = np.array([0, 1, 1, 1, 0, -1, -1, -1], dtype=np.int64)
"""East component of each move, in cells."""

DY = np.array([1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)
"""North component of each move, in cells."""

IS_DIAGONAL = (DX != 0) & (DY != 0)
"""True for NE, SE, SW, NW."""

STEP_LENGTH = np.where(IS_DIAGONAL, math.sqrt(2.0), 1.0)
"""Length of one move in world units: 1 orthogonal, sqrt(2) diagonal (also its A* cost)."""

DIAGONAL_RULES: tuple[str, ...] = ("free", "no-corner-cut")
"""``free``: a diagonal move needs only its target cell free (the paper's rule).
``no-corner-cut``: both orthogonal neighbours it passes must be free too."""

INDEX: dict[str, int] = {name: i for i, name in enumerate(NAMES)}


def delta(action: int) -> tuple[int, int]:
    """(dx, dy) of move ``action`` (0..7)."""
    return int(DX[action]), int(DY[action])


def from_delta(dx: int, dy: int) -> int:
    """Index of the move with components (dx, dy); ValueError if it is not one of the 8."""
    for i in range(8):
        if DX[i] == dx and DY[i] == dy:
            return i
    raise ValueError(f"({dx}, {dy}) is not one of the 8 moves")


def rule_code(diagonal: str) -> int:
    """0 for ``free``, 1 for ``no-corner-cut``; ConfigError naming the allowed rules otherwise."""
    return DIAGONAL_RULES.index(check_choice("diagonal", diagonal, DIAGONAL_RULES))


HEADING = np.arange(8) * (math.pi / 4)
"""Heading of each move, radians clockwise from north (the goal_direction convention)."""

TIE_TOL = 1e-12
"""Two moves whose angular errors differ by less than this are tied (radians)."""


@njit(cache=True, inline="always")
def bearing_gap(i, bearing):
    """The angle (radians, in [0, pi]) between move ``i``'s heading and ``bearing``."""
    return abs((HEADING[i] - bearing + math.pi) % (2 * math.pi) - math.pi)


@njit(cache=True)
def closest_to_bearing_one(mask, bearing):
    """The goal-closest tie-break for one cell (numba-callable; :func:`closest_to_bearing` runs
    it on every row, so there is one implementation): of the moves in bitmask ``mask`` (bits
    0..7), the one whose heading is closest to ``bearing`` (radians clockwise from north); ties
    within :data:`TIE_TOL` go to the lowest index; an empty mask, or a bearing that is not
    finite, gives 0."""
    if mask & 0xFF == 0 or not np.isfinite(bearing):
        return 0
    best = np.inf
    for i in range(8):
        if (mask >> i) & 1:
            gap = bearing_gap(i, bearing)
            if gap < best:
                best = gap
    for i in range(8):
        if (mask >> i) & 1:
            gap = bearing_gap(i, bearing)
            if gap <= best + TIE_TOL:
                return i
    return 0


@njit(cache=True)
def _closest_many(masks, bearings, out):
    for k in range(masks.shape[0]):
        out[k] = closest_to_bearing_one(masks[k], bearings[k])


def closest_to_bearing(masks, bearings) -> np.ndarray:
    """For each row, the move in bitmask ``masks`` whose heading is closest to ``bearings``
    (radians clockwise from north); ties within :data:`TIE_TOL` go to the lowest index; an empty
    mask gives 0. The one goal-closest tie-break of gridnav: the evaluation expert, the
    ``bearing`` dataset expert, the ``bearing`` relabelling and DAgger all call it (row by row,
    :func:`closest_to_bearing_one`). Scalars in, a 0-d array out."""
    masks = np.asarray(masks, dtype=np.int64)
    b = np.asarray(bearings, dtype=np.float64)
    shape = np.broadcast_shapes(masks.shape, b.shape)
    masks = np.ascontiguousarray(np.broadcast_to(masks, shape).ravel())
    b = np.ascontiguousarray(np.broadcast_to(b, shape).ravel())
    out = np.empty(masks.shape[0], dtype=np.int64)
    _closest_many(masks, b, out)
    return out.reshape(shape)
