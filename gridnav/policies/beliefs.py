"""What a robot knows from its own observations: the goal cell, and an occupancy map built from
its rays (a belief map), batched over many episodes.

Everything here uses only the observation columns of :func:`gridnav.evaluate.observe`
(sensor_0..7, distance_to_goal, goal_direction, cell_x, cell_y) and the arena's height and
width in cells (the robot knows the size of the rectangle it drives in), never a world's
occupancy.

Readings -> cells, the grid's rule (:mod:`gridnav.sensors`): a reading of ``k`` along ray ``i``
says the ``k`` cells after the agent's cell are free and the next one (when inside the arena)
is blocked. A float reading (the physics backend's) is rounded to the nearest whole number of
cells first, so exact physics readings give the grid's cells. Each cell counts its free and its
blocked evidence; it is believed blocked when its blocked count exceeds its free count (noise
therefore cannot block a cell that has been seen free as often). Unknown cells are believed free.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..directions import DX, DY
from ..sensors import lattice_readings

_DX = DX.copy()
_DY = DY.copy()

UNKNOWN, FREE, BLOCKED = 0, 1, 2
"""Cell states of :meth:`BeliefMaps.state`."""


def goal_cells(obs) -> np.ndarray:
    """(N, 2) goal cells (x, y) implied by each row's cell, distance_to_goal and goal_direction
    (clockwise from north, so dx = d sin(b), dy = d cos(b)), rounded to whole cells."""
    d = np.asarray(obs["distance_to_goal"], dtype=np.float64)
    b = np.asarray(obs["goal_direction"], dtype=np.float64)
    gx = np.rint(np.asarray(obs["cell_x"], dtype=np.float64) + d * np.sin(b))
    gy = np.rint(np.asarray(obs["cell_y"], dtype=np.float64) + d * np.cos(b))
    return np.column_stack([gx, gy]).astype(np.int64)


def readings(obs) -> np.ndarray:
    """(N, 8) float64 readings of the observation rows along the 8 moves: with 16 or 32 rays,
    the lattice rays (:func:`gridnav.sensors.lattice_readings`; the maps use those only)."""
    return lattice_readings(obs)


@njit(cache=True)
def _update(free, blocked, eps, xs, ys, reads):
    n_e, h, w = free.shape
    for k in range(xs.shape[0]):
        e = eps[k]
        x0 = xs[k]
        y0 = ys[k]
        free[e, y0, x0] += 1
        for i in range(8):
            r = reads[k, i]
            n = int(math.floor(r + 0.5)) if r > 0 else 0
            x = x0
            y = y0
            for _ in range(n):
                x += _DX[i]
                y += _DY[i]
                if not (0 <= x < w and 0 <= y < h):
                    break
                free[e, y, x] += 1
            x += _DX[i]
            y += _DY[i]
            if 0 <= x < w and 0 <= y < h:
                blocked[e, y, x] += 1


def arena_shape(worlds) -> tuple[int, int]:
    """(height, width) in cells of the arena a batch of episodes drives in (its first world's;
    (1, 1) for an empty batch)."""
    return tuple(int(v) for v in worlds[0].occupancy.shape) if len(worlds) else (1, 1)


class BeliefMaps:
    """One belief map per episode, ``[episode, y, x]``: counts of free and blocked evidence.
    ``shape``: the arena's (height, width) in cells, or one int for a square's side."""

    def __init__(self, episodes: int, shape):
        h, w = (shape, shape) if np.ndim(shape) == 0 else shape
        self.shape = (int(h), int(w))
        self.free = np.zeros((episodes, *self.shape), dtype=np.int32)
        self.blocked = np.zeros((episodes, *self.shape), dtype=np.int32)

    def update(self, obs, episodes) -> None:
        """Add the evidence of each observation row (its cell and its 8 rays) to its episode's map."""
        eps = np.ascontiguousarray(episodes, dtype=np.int64)
        xs = np.ascontiguousarray(obs["cell_x"], dtype=np.int64)
        ys = np.ascontiguousarray(obs["cell_y"], dtype=np.int64)
        _update(self.free, self.blocked, eps, xs, ys, np.ascontiguousarray(readings(obs)))

    def occupancy(self, e: int) -> np.ndarray:
        """Episode ``e``'s believed occupancy ``[y, x]`` (unknown cells free)."""
        return self.blocked[e] > self.free[e]

    def state(self, e: int) -> np.ndarray:
        """``[y, x]`` int8: UNKNOWN, FREE or BLOCKED (blocked when blocked evidence wins)."""
        out = np.full(self.shape, UNKNOWN, dtype=np.int8)
        out[self.free[e] > 0] = FREE
        out[self.blocked[e] > self.free[e]] = BLOCKED
        return out

    def forget_blocked(self, e: int) -> None:
        """Drop episode ``e``'s blocked evidence (when the believed map cuts the goal off)."""
        self.blocked[e] = 0


def egocentric_crops(maps: BeliefMaps, episodes, xs, ys, radius: int) -> np.ndarray:
    """(N, 2, 2r+1, 2r+1) float32 crops of the belief maps centred on each row's cell, north up
    (row 0 = the northernmost): channel 0 known-free, channel 1 known-blocked (outside the arena
    counts as blocked); a cell with neither is unknown."""
    r = int(radius)
    side = 2 * r + 1
    n = len(episodes)
    out = np.zeros((n, 2, side, side), dtype=np.float32)
    h, w = maps.shape
    for k, e in enumerate(np.asarray(episodes, dtype=np.int64)):
        st = maps.state(int(e))
        padded = np.full((h + 2 * r, w + 2 * r), BLOCKED, dtype=np.int8)
        padded[r:r + h, r:r + w] = st
        x, y = int(xs[k]), int(ys[k])
        win = padded[y:y + side, x:x + side][::-1]  # rows y-r..y+r, flipped so north is row 0
        out[k, 0] = win == FREE
        out[k, 1] = win == BLOCKED
    return out
