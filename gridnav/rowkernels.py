"""The compiled kernels of dataset generation (:mod:`gridnav.dataset`): a run's world drawn
from its stream, its expert path (the paper's A*, the bearing expert or gridnav's A*), and its
rows written into preallocated column buffers."""

from __future__ import annotations

import numpy as np
from numba import njit

from ._rng import pcg64_seeded
from .directions import closest_to_bearing_one
from .expert import _DX, _DY, optimal_mask_at, trace_path
from .paper_expert import paper_clean, paper_scratch, paper_search_optimal
from .portable import atan2_cw
from .sensors import bearing, ray_counts, ray_readings
from .world import build_from_stream


@njit(cache=True, inline="always")
def bearing_path(occ, g, closed, sx, sy, gx, gy, rule, btab, size, px, py):
    """Write the bearing expert's path from (sx, sy) to (gx, gy) into ``px, py``; returns its length.
    The goal bearing is ``btab``'s (see :func:`bearing_table`), or with an empty ``btab`` the same
    value computed (:func:`gridnav.portable.atan2_cw`), for grids too large for a table."""
    x = sx
    y = sy
    n = 1
    px[0] = x
    py[0] = y
    while x != gx or y != gy:
        b = btab[gy - y + size - 1, gx - x + size - 1] if btab.shape[0] else atan2_cw(float(gx - x), float(gy - y))
        i = closest_to_bearing_one(optimal_mask_at(occ, g, closed, x, y, rule), b)
        x += _DX[i]
        y += _DY[i]
        px[n] = x
        py[n] = y
        n += 1
    return n


@njit(cache=True, inline="always")
def write_rows(r, n, rows, expert, occ, gx, gy, rule, size, g, closed, pmask, px, py,
                o_run, o_x, o_y, o_act, o_mask, o_gx, o_gy):
    """Fill run ``r``'s rows (path ``px[:n], py[:n]`` less the goal) but their sensors; returns the next free row."""
    for k in range(n - 1):
        x = px[k]
        y = py[k]
        o_run[rows] = r
        o_x[rows] = x
        o_y[rows] = y
        if expert == 0:  # the search computed it (the same function)
            o_mask[rows] = pmask[y * size + x]
        else:
            o_mask[rows] = optimal_mask_at(occ, g, closed, x, y, rule)
        for i in range(8):
            if px[k + 1] == x + _DX[i] and py[k + 1] == y + _DY[i]:
                o_act[rows] = i
        o_gx[rows] = gx
        o_gy[rows] = gy
        rows += 1
    return rows


@njit(cache=True)
def runs_kernel(seed, lo, hi, size, prob, walls, wmin, wmax, min_dist, rule, max_attempts,
                 block_size, expert, btab, vx, vy, g, parent, closed, kf, kg, ks, knode, px, py,
                 o_run, o_x, o_y, o_sens, o_act, o_mask, o_gx, o_gy, fail):
    """Generate runs lo..hi-1 into the row buffers (``g .. py``: an :class:`~gridnav.expert.Workspace`)
    with expert ``expert`` (index into :data:`gridnav.dataset.EXPERTS`; ``btab[dy + size - 1, dx + size - 1]``
    is :func:`gridnav.sensors.bearing` of (dx, dy), for the bearing expert; ``vx, vy``: the ray
    vectors when there are more than 8 rays, empty for 8: ``o_sens`` then holds float readings).
    Returns (next run, rows written): stops early when the buffers are full, or at a run whose
    world cannot be generated (fail[0] = run, fail[1:3] = attempts failing the distance /
    connectivity constraint)."""
    cap = o_run.shape[0]
    occ = np.empty((size, size), dtype=np.bool_)
    sg = np.empty(4, dtype=np.int64)
    block = np.empty(block_size)
    cell_g, cell_e, ent, hkey, hidx = paper_scratch(size, size)
    paper_clean(cell_g)
    pmask = np.empty(size * size, dtype=np.int64)
    rows = 0
    for r in range(lo, hi):
        st = pcg64_seeded(seed, r)
        if not build_from_stream(st, block, max_attempts, size, prob, walls, wmin, wmax, min_dist, rule, True, occ,
                                 sg, g, parent, closed, kf, kg, ks, knode, fail):
            fail[0] = r
            return r, rows
        gx = sg[2]
        gy = sg[3]
        if expert == 0:  # the paper's forward A*
            n = paper_search_optimal(occ, sg[0], sg[1], gx, gy, rule, cell_g, cell_e, ent, hkey, hidx,
                                     px, py, g, closed, pmask)
        elif expert == 1:  # the bearing-closest optimal move, from the start on
            n = bearing_path(occ, g, closed, sg[0], sg[1], gx, gy, rule, btab, size, px, py)
        else:
            n = trace_path(parent, sg[1] * size + sg[0], size, px, py)
        if rows + n - 1 > cap:
            return r, rows
        if vx.shape[0]:
            ray_readings(occ, px[:n - 1], py[:n - 1], vx, vy, o_sens[rows:rows + n - 1])
        else:
            ray_counts(occ, px[:n - 1], py[:n - 1], o_sens[rows:rows + n - 1])
        rows = write_rows(r, n, rows, expert, occ, gx, gy, rule, size, g, closed, pmask, px, py,
                           o_run, o_x, o_y, o_act, o_mask, o_gx, o_gy)
    return hi, rows


def bearing_table(size: int) -> np.ndarray:
    """``bearing(dx, dy)`` at ``[dy + size - 1, dx + size - 1]`` for |dx|, |dy| < size: the
    goal_direction column's own values, so the bearing expert sees exactly what the rows hold."""
    d = np.arange(-(size - 1), size, dtype=np.float64)
    return np.ascontiguousarray(bearing(d[None, :], d[:, None]))
