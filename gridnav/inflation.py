"""Configuration-space inflation for a robot wider than a cell.

A disc of radius ``R`` cells whose centre sits on a cell centre overlaps an obstacle cell when
the distance from that centre to the obstacle's unit square is below ``R``. :func:`inflate`
marks such cells blocked ("lethal for the centre", as nav2's inflation layer says), the map's
outside counting as obstacle, so the grid's move rules can plan for the centre alone.

Why the grid's own moves then keep the whole disc clear: a move joins two free centres of one
unit square Q of centres (its four corners for a diagonal, two of them for an orthogonal
move). The region within ``R`` of an obstacle cell is convex and every horizontal or vertical
section of it is an interval at least one cell long around the cell's own integer-aligned
span, so it cannot meet Q (or an edge of Q) without containing one of Q's corners. With the
``no-corner-cut`` rule a diagonal needs all four corners free, and an orthogonal move needs its
two: the disc swept along any legal move stays at least ``R`` from every obstacle. Under the
``free`` rule a diagonal may pass closer, so physics runs on inflated maps use
``no-corner-cut``, as they do anyway.

:class:`InflatedWorld` is a :class:`gridnav.GridWorld` whose ``occupancy`` is the inflated grid
(what the expert, the grid backend, start/goal drawing and scenario checks use) and which keeps
the raw ``obstacles`` (what the physics disc collides with and its sensors measure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from numba import njit

from .errors import ConfigError
from .validate import check_grid, check_number
from .world import GridWorld

MAX_RADIUS = 64.0
"""The largest inflation radius, in cells."""


def _half_widths(radius: float) -> np.ndarray:
    """For each row offset dy in [-k, k] (k the reach in cells), the largest |dx| whose obstacle
    cell lies strictly within ``radius`` of a cell centre; -1 where no cell of that row does.
    The distance from a centre to the cell at offset (dx, dy) is
    hypot(max(0, |dx| - 1/2), max(0, |dy| - 1/2))."""
    k = int(math.ceil(radius + 0.5))
    out = np.full(2 * k + 1, -1, dtype=np.int64)
    r2 = Fraction(radius) ** 2  # exact: the comparison is decided by the float's own value
    half = Fraction(1, 2)
    for dy in range(-k, k + 1):
        ey2 = max(Fraction(0), abs(dy) - half) ** 2
        if ey2 >= r2:
            continue
        w = 0
        while (w + half) ** 2 + ey2 < r2:  # the cell at dx = w + 1 is within reach too
            w += 1
        out[dy + k] = w
    return out


@njit(cache=True)
def _dilate(occ, widths):
    h, w = occ.shape
    k = (widths.shape[0] - 1) // 2
    # prefix[y + k, x + k + 1]: blocked cells of padded row y left of padded column x (outside = blocked)
    ph, pw = h + 2 * k, w + 2 * k
    prefix = np.zeros((ph, pw + 1), dtype=np.int64)
    for py in range(ph):
        y = py - k
        run = 0
        for px in range(pw):
            x = px - k
            if y < 0 or y >= h or x < 0 or x >= w or occ[y, x]:
                run += 1
            prefix[py, px + 1] = run
    out = np.zeros((h, w), dtype=np.bool_)
    for y in range(h):
        for x in range(w):
            for j in range(2 * k + 1):
                hw = widths[j]
                if hw < 0:
                    continue
                py = y + j  # row y + (j - k), padded by k
                lo = x + k - hw
                if prefix[py, lo + 2 * hw + 1] - prefix[py, lo] > 0:
                    out[y, x] = True
                    break
    return out


def inflate(occupancy, radius: float) -> np.ndarray:
    """The cells whose centre lies strictly within ``radius`` cells of an obstacle cell or of
    the grid's edge, plus the obstacle cells themselves: a (H, W) bool array (True = blocked
    for the centre). ``radius`` in [0, :data:`MAX_RADIUS`]; below 1/2 nothing is added."""
    occ = check_grid("occupancy", occupancy)
    r = check_number("radius", radius, 0.0, MAX_RADIUS)
    if r <= 0.5:
        return occ.copy()
    return _dilate(occ, _half_widths(r))


@dataclass(frozen=True, eq=False)
class InflatedWorld(GridWorld):
    """A world for a disc of ``radius`` cells: ``occupancy`` is the raw ``obstacles`` inflated
    by ``radius`` (:func:`inflate`), start and goal free in it."""

    obstacles: np.ndarray
    """(H, W) bool, the raw map the disc collides with and its sensors measure."""
    radius: float
    """The disc's radius, in cells, that ``occupancy`` was inflated by."""

    def __post_init__(self):
        super().__post_init__()
        raw = check_grid("obstacles", self.obstacles)
        if raw.shape != self.occupancy.shape:
            raise ConfigError("obstacles", f"an array of shape {raw.shape}", f"the occupancy's shape {self.occupancy.shape}")
        object.__setattr__(self, "obstacles", raw)
        object.__setattr__(self, "radius", check_number("radius", self.radius, 0.0, MAX_RADIUS))

    @classmethod
    def of(cls, obstacles, start, goal, radius: float, inflated: np.ndarray | None = None) -> "InflatedWorld":
        """The world of ``obstacles`` inflated by ``radius`` (``inflated``: that grid, already
        computed, for many worlds on one map)."""
        grid = inflate(obstacles, radius) if inflated is None else inflated
        return cls(grid, start, goal, obstacles, radius)

    def __eq__(self, other):
        if not isinstance(other, InflatedWorld):
            return NotImplemented
        return GridWorld.__eq__(self, other) and self.radius == other.radius \
            and np.array_equal(self.obstacles, other.obstacles)

    __hash__ = None
