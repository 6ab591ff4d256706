"""The A* expert: optimal paths, the goal distance field, and every optimal move at every cell.

Moves are 8-connected with cost 1 (orthogonal) and sqrt(2) (diagonal); legality follows the
diagonal rule (``free`` or ``no-corner-cut``, see :mod:`gridnav.directions`). Both rules give
symmetric move sets, so a Dijkstra pass from the goal gives every cell's cost-to-go.

A* runs from the goal back to the start, so one search yields both the path and the exact
cost-to-go of every cell it closes (which is what labels the optimal moves). Tie-breaking
(documented, deterministic): the open list is a binary heap ordered by ``f = g + h`` (float64; g
the cost from the goal, h the Euclidean distance to the start), then by larger ``g``, then by
insertion order; neighbours are generated in direction order N, NE, E, SE, S, SW, W, NW, and a
cell's successor toward the goal changes only on a strictly smaller ``g``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .directions import DX, DY, STEP_LENGTH, rule_code
from .errors import ConfigError, NoPathError
from .validate import check_cell, check_grid

_DX = DX.copy()
_DY = DY.copy()
_COST = STEP_LENGTH.copy()
TOL = 1e-9
"""Two path costs closer than this are equal (distinct costs a + b*sqrt(2) on grids up to a few
hundred cells apart differ by far more)."""


@njit(cache=True, inline="always")
def cuts_a_corner(occ, x, y, nx, ny, rule):
    """Whether the move from (x, y) to the free inside cell (nx, ny) is a diagonal that
    ``rule`` 1 (no-corner-cut) forbids: one of its two orthogonal neighbours is blocked."""
    return rule == 1 and nx != x and ny != y and (occ[y, nx] or occ[ny, x])


@njit(cache=True, inline="always")
def legal(occ, x, y, i, rule):
    """Whether move ``i`` from free cell (x, y) is allowed under ``rule`` (0 free, 1 no-corner-cut)."""
    h, w = occ.shape
    nx = x + _DX[i]
    ny = y + _DY[i]
    if nx < 0 or ny < 0 or nx >= w or ny >= h or occ[ny, nx]:
        return False
    return not cuts_a_corner(occ, x, y, nx, ny, rule)


class Workspace:
    """The search scratch arrays of gridnav, for grids of ``ncell`` cells (reused across calls):
    every A* and Dijkstra pass (:func:`search_kernel`, :func:`dijkstra_kernel`), the world
    generator and the dataset kernel run on one of these.

    ``g`` cost-to-go per cell (c = y*w + x), ``parent`` successor toward the goal, ``closed``
    settled cells; ``kf``, ``kg``, ``ks``, ``knode`` the binary heap, slot i holding an entry's
    keys and cell (:func:`_kpush`, :func:`_kpop`); ``path_x``, ``path_y`` room for a traced path.
    """

    def __init__(self, ncell: int):
        cap = 8 * ncell + 1  # at most one entry per improving relaxation, plus the goal
        self.g = np.empty(ncell)
        self.parent = np.empty(ncell, dtype=np.int32)  # a cell index (ncell < 2^31: gridnav.maps.MAX_CELLS)
        self.closed = np.empty(ncell, dtype=np.bool_)
        self.kf = np.empty(cap)
        self.kg = np.empty(cap)
        self.ks = np.empty(cap, dtype=np.int64)
        self.knode = np.empty(cap, dtype=np.int64)
        self.path_x = np.empty(ncell, dtype=np.int64)
        self.path_y = np.empty(ncell, dtype=np.int64)

    def arrays(self):
        """The arguments ``g .. knode`` of :func:`search_kernel` (and of ``world.build_world``)."""
        return self.g, self.parent, self.closed, self.kf, self.kg, self.ks, self.knode

    def heap_arrays(self):
        """The arguments ``g, closed, kf .. knode`` of :func:`dijkstra_kernel`."""
        return self.g, self.closed, self.kf, self.kg, self.ks, self.knode


@njit(cache=True, inline="always")
def _dist(dx, dy):
    """The Euclidean length of the integer offset (dx, dy): the correctly rounded square root
    of the exact ``dx*dx + dy*dy``, the same bits on every machine (libm's ``hypot`` is not
    correctly rounded and differs between versions)."""
    return math.sqrt(float(dx * dx + dy * dy))


@njit(cache=True)
def _dist_table(n):
    """:func:`_dist` at ``[dx + n - 1, dy + n - 1]`` for |dx|, |dy| < n."""
    t = np.empty((2 * n - 1, 2 * n - 1))
    for i in range(2 * n - 1):
        for j in range(2 * n - 1):
            t[i, j] = _dist(i - (n - 1), j - (n - 1))
    return t


_DIST_N = 64
_DIST_TABLE = _dist_table(_DIST_N)
"""The search heuristic's values for offsets below 64 cells, looked up instead of computed
(the same float64 values, about 1 us less per dataset run on 20x20 grids)."""


@njit(cache=True, inline="always")
def _heuristic(dx, dy):
    if -_DIST_N < dx < _DIST_N and -_DIST_N < dy < _DIST_N:
        return _DIST_TABLE[dx + _DIST_N - 1, dy + _DIST_N - 1]
    return _dist(dx, dy)


@njit(cache=True, inline="always")
def _first(fa, ga, sa, fb, gb, sb):
    """Whether key (fa, ga, sa) pops before (fb, gb, sb): smaller f, then larger g, then
    earlier push."""
    if fa != fb:
        return fa < fb
    if ga != gb:
        return ga > gb
    return sa < sb


@njit(cache=True, inline="always")
def _kpush(kf, kg, ks, knode, n, f, gv, sq, v):
    """Push onto the heap whose slot i holds (kf, kg, ks, knode)[i] (keys inline, hole sift)."""
    i = n
    while i > 0:
        p = (i - 1) >> 1
        if _first(f, gv, sq, kf[p], kg[p], ks[p]):
            kf[i] = kf[p]
            kg[i] = kg[p]
            ks[i] = ks[p]
            knode[i] = knode[p]
            i = p
        else:
            break
    kf[i] = f
    kg[i] = gv
    ks[i] = sq
    knode[i] = v
    return n + 1


@njit(cache=True, inline="always")
def _kpop(kf, kg, ks, knode, n):
    """Remove slot 0 (read it first); returns the new size."""
    n -= 1
    f = kf[n]
    gv = kg[n]
    sq = ks[n]
    v = knode[n]
    i = 0
    while True:
        j = 2 * i + 1
        if j >= n:
            break
        if j + 1 < n and _first(kf[j + 1], kg[j + 1], ks[j + 1], kf[j], kg[j], ks[j]):
            j += 1
        if not _first(kf[j], kg[j], ks[j], f, gv, sq):
            break
        kf[i] = kf[j]
        kg[i] = kg[j]
        ks[i] = ks[j]
        knode[i] = knode[j]
        i = j
    kf[i] = f
    kg[i] = gv
    ks[i] = sq
    knode[i] = v
    return n


@njit(cache=True)
def search_kernel(occ, sx, sy, gx, gy, rule, complete, g, parent, closed, kf, kg, ks, knode):
    """A* from the goal back to the start (heuristic: Euclidean distance to the start).

    Returns the optimal cost (inf when unreachable). Afterwards ``parent`` leads from the start
    to the goal along the chosen optimal path and ``g[c]`` (c = y*w + x) is c's exact
    cost-to-go for every closed cell. With ``complete`` the search goes on until every cell with
    f <= cost is closed, so every cell on any optimal path is closed with its exact cost-to-go.

    The heap keeps its keys in place (slot i of ``kf, kg, ks, knode``):
    the key (f, -g, push number) is a total order, so the pops are those of any other heap.
    """
    h, w = occ.shape
    ncell = h * w
    for k in range(ncell):
        g[k] = np.inf
        parent[k] = -1
        closed[k] = False
    s = sy * w + sx
    goal = gy * w + gx
    g[goal] = 0.0
    n = _kpush(kf, kg, ks, knode, 0, _heuristic(gx - sx, gy - sy), 0.0, 0, goal)
    pushes = 1
    best = np.inf
    while n > 0:
        fu = kf[0]
        u = knode[0]
        n = _kpop(kf, kg, ks, knode, n)
        if fu > best + TOL:
            break
        if closed[u]:
            continue
        closed[u] = True
        if u == s:
            best = g[s]
            if not complete:
                break
        ux = u % w
        uy = u // w
        gu = g[u]
        for i in range(8):
            if not legal(occ, ux, uy, i, rule):
                continue
            vx = ux + _DX[i]
            vy = uy + _DY[i]
            v = vy * w + vx
            if closed[v]:
                continue
            ng = gu + _COST[i]
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                n = _kpush(kf, kg, ks, knode, n, ng + _heuristic(sx - vx, sy - vy), ng, pushes, v)
                pushes += 1
    return best


@njit(cache=True)
def trace_path(parent, s, w, path_x, path_y):
    """Write the path start..goal from a finished :func:`search_kernel`; returns its length."""
    n = 0
    v = s
    while v != -1:
        path_x[n] = v % w
        path_y[n] = v // w
        n += 1
        v = parent[v]
    return n


@njit(cache=True)
def dijkstra_kernel(occ, gx, gy, rule, g, closed, kf, kg, ks, knode):
    """Cost-to-go from every cell to (gx, gy) into ``g[c]`` (c = y*w + x; inf where unreachable);
    ``closed[c]`` marks the cells settled. Runs on the A* heap with the keys ``g`` and push
    number held at 0, so entries are ordered by cost alone."""
    h, w = occ.shape
    for k in range(h * w):
        g[k] = np.inf
        closed[k] = False
    goal = gy * w + gx
    g[goal] = 0.0
    n = _kpush(kf, kg, ks, knode, 0, 0.0, 0.0, 0, goal)
    while n > 0:
        d = kf[0]
        u = knode[0]
        n = _kpop(kf, kg, ks, knode, n)
        if d > g[u]:
            continue
        closed[u] = True
        ux = u % w
        uy = u // w
        for i in range(8):
            if not legal(occ, ux, uy, i, rule):
                continue
            v = (uy + _DY[i]) * w + ux + _DX[i]
            nd = d + _COST[i]
            if nd < g[v]:
                g[v] = nd
                n = _kpush(kf, kg, ks, knode, n, nd, 0.0, 0, v)


@njit(cache=True, inline="always")
def optimal_mask_at(occ, g, exact, x, y, rule):
    """Bitmask (bit i = move i) of the moves from (x, y) that lie on some optimal path: legal
    under ``rule`` and onto a cell t with ``exact[t]`` whose cost-to-go ``g[t]`` plus the move's
    cost equals ``g`` at (x, y) within :data:`TOL` (``g`` flat, c = y*w + x). 0 at the goal and
    where the cost is infinite. The one optimal-move rule: the dataset kernel (on a finished
    :func:`search_kernel`, exact = closed) and :func:`optimal_moves` (on a distance field) call it."""
    w = occ.shape[1]
    d = g[y * w + x]
    m = 0
    if not (d < np.inf) or d == 0.0:
        return 0
    for i in range(8):
        if legal(occ, x, y, i, rule):
            t = (y + _DY[i]) * w + x + _DX[i]
            if exact[t] and abs(g[t] + _COST[i] - d) <= TOL:
                m |= 1 << i
    return m


@njit(cache=True)
def distance_kernel(occ, gx, gy, rule, g, reach, stack, moves, cx, cy):
    """Cost-to-go from every cell to (gx, gy) under move rule ``rule`` (0 free, 1 no-corner-cut)
    into ``g[c]`` (c = y*w + x; inf where unreachable) and ``reach[c]`` (reachable), as
    :func:`_bucket_field` computes it. One copy per rule, the rule a constant in each, so the
    move checks compile without branches (3x faster than with the rule a variable); the free
    rule's checks are cheapest in one pass over the grid first, the other's where a cell is
    settled (measured)."""
    if rule == 0:
        _bucket_field(occ, gx, gy, 0, True, g, reach, stack, moves, cx, cy)
    else:
        _bucket_field(occ, gx, gy, 1, False, g, reach, stack, moves, cx, cy)


@njit(cache=True, inline="always")
def _bucket_field(occ, gx, gy, rule, first, g, reach, stack, moves, cx, cy):
    """Cost-to-go from every cell to (gx, gy) into ``g[c]`` (c = y*w + x; inf where unreachable)
    and ``reach[c]`` (reachable): bit for bit the values of :func:`dijkstra_kernel`
    (tested), in a third of its time. Scratch: ``stack`` (3, 8 * cells + 1) int64, ``moves``
    (cells,) int64 (with ``first``, each cell's bitmask of legal moves, computed up front);
    ``cx[c], cy[c]`` are the x and y of cell c.

    Both compute, for each cell, the least over its paths to the goal of the path's cost summed
    in float64 from the goal on (``fl(g[u] + cost)`` is monotone in ``g[u]``, so every
    label-setting order settles each cell at that least value). Here the order is by buckets of
    width 1, the shorter move's cost, instead of a heap: the cells of bucket b (b <= g < b + 1)
    are final once the buckets before it are done, and their moves reach buckets b+1 and b+2
    only, so three stacks in turn hold the buckets b, b+1, b+2. The moves are the expert's
    (:func:`legal`, relaxed from the settled cell as ``dijkstra_kernel`` does);
    the relaxation has no branches (an illegal move "relaxes" the cell itself, which changes
    nothing)."""
    h, w = occ.shape
    for y in range(h):
        for x in range(w):
            c = y * w + x
            if first:
                m = 0
                for i in range(8):
                    m |= legal(occ, x, y, i, rule) << i
                moves[c] = m
            g[c] = np.inf
            reach[c] = False
    goal = gy * w + gx
    g[goal] = 0.0
    stack[0, 0] = goal
    n0, n1, n2 = 1, 0, 0  # entries in buckets b, b+1, b+2
    s0, s1, s2 = 0, 1, 2  # their stacks
    top = 2.0  # b + 2
    while n0 + n1 + n2 > 0:
        for j in range(n0):
            u = stack[s0, j]
            if reach[u]:  # settled through an earlier entry
                continue
            reach[u] = True
            gu = g[u]
            ux = cx[u]
            uy = cy[u]
            for i in range(8):
                ok = (moves[u] >> i) & 1 if first else legal(occ, ux, uy, i, rule)
                v = u + _DY[i] * w + _DX[i] if ok else u
                nd = gu + _COST[i]
                gv = g[v]
                better = nd < gv
                g[v] = nd if better else gv
                near = nd < top
                stack[s1, n1] = v
                stack[s2, n2] = v
                n1 += better and near
                n2 += better and not near
        n0, n1, n2 = n1, n2, 0
        s0, s1, s2 = s1, s2, s0
        top += 1.0


@njit(cache=True)
def mask_field(occ, g, exact, rule, out):
    """The optimal-move bitmask of every cell into ``out`` [y, x] (0 at blocked cells), from the
    cost-to-go ``g`` and the cells it reaches (``exact``)."""
    h, w = occ.shape
    for y in range(h):
        for x in range(w):
            out[y, x] = 0 if occ[y, x] else optimal_mask_at(occ, g, exact, x, y, rule)


def astar(occupancy, start, goal, diagonal: str = "free") -> list[tuple[int, int]]:
    """Optimal path from ``start`` to ``goal`` as (x, y) cells, both ends included.

    Raises :class:`NoPathError` when the goal cannot be reached under ``diagonal``.
    """
    path, _ = astar_with_cost(occupancy, start, goal, diagonal)
    return path


def astar_with_cost(occupancy, start, goal, diagonal: str = "free"):
    """(path, cost) as :func:`astar`; cost in world units (cells)."""
    occ = check_grid("occupancy", occupancy)
    sx, sy = check_cell("start", start, occ)
    gx, gy = check_cell("goal", goal, occ)
    ws = Workspace(occ.size)
    cost = search_kernel(occ, sx, sy, gx, gy, rule_code(diagonal), False, *ws.arrays())
    if not cost < np.inf:
        raise NoPathError(f"no path from {(sx, sy)} to {(gx, gy)} under diagonal rule {diagonal!r}")
    n = trace_path(ws.parent, sy * occ.shape[1] + sx, occ.shape[1], ws.path_x, ws.path_y)
    return [(int(ws.path_x[k]), int(ws.path_y[k])) for k in range(n)], float(cost)


def distance_field(occupancy, goal, diagonal: str = "free") -> np.ndarray:
    """Optimal cost from every cell to ``goal`` -> float64 [y, x]; inf where blocked/unreachable."""
    occ = check_grid("occupancy", occupancy)
    gx, gy = check_cell("goal", goal, occ)
    ws = Workspace(occ.size)
    dijkstra_kernel(occ, gx, gy, rule_code(diagonal), *ws.heap_arrays())
    return ws.g.reshape(occ.shape)


def optimal_moves(occupancy, goal, diagonal: str = "free", dist=None) -> np.ndarray:
    """Bitmask of every optimal move at every cell -> uint8 [y, x] (bit i = direction i).

    0 at the goal, at blocked cells and at cells that cannot reach the goal. ``dist`` may pass
    a precomputed :func:`distance_field` for the same arguments.
    """
    occ = check_grid("occupancy", occupancy)
    if dist is None:
        dist = distance_field(occ, goal, diagonal)
    try:
        g = np.ascontiguousarray(dist, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError("dist", type(dist).__name__, "a distance_field of the grid") from None
    if g.shape != occ.shape:
        raise ConfigError("dist", f"an array of shape {g.shape}", f"a distance_field of the grid, shape {occ.shape}")
    g = g.ravel()
    out = np.zeros(occ.shape, dtype=np.uint8)
    mask_field(occ, g, np.isfinite(g), rule_code(diagonal), out)
    return out


def mask_to_actions(mask: int) -> list[int]:
    """The direction indices set in a bitmask."""
    return [i for i in range(8) if mask >> i & 1]
