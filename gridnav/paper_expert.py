"""The paper's A* expert: the tie-breaking of the paper's published generator, in gridnav's frame.

The rules (issue 10, "The paper's expert, as rules"):

- **Frame.** The paper indexes its grid ``grid[y][x]`` with y growing downward, so its y is
  ``paper_y = (height - 1) - y`` in gridnav's north-up frame. Cells are ordered
  lexicographically on ``(x, paper_y)``: west first, then north.
- **Search.** Forward A* from the start to the goal, 8-connected, legality by gridnav's diagonal
  rule (the paper: ``free``). Step cost 1.0 or sqrt(2) in float64; g is summed step by step
  along the path; h is the Euclidean distance to the goal, ``sqrt(dx*dx + dy*dy)`` in float64;
  ``f = g + h``.
- **Queue.** Entries ordered by ``(f, g, cell, path)``, the path (start .. cell, both included)
  compared cell by cell as Python compares lists of tuples (a proper prefix is smaller). Every
  neighbour is pushed; a cell is closed when first popped; the goal is tested on pop; popping a
  closed cell is skipped.

What the kernel does instead of literally pushing every neighbour, with the same result: a
cell's first pop is the smallest-key entry pushed for it before it closes, and for one cell the
key order is the order of (g, path) (h is the same, and ``fl(g + h)`` does not decrease with g).
So the kernel skips a push whose g is larger than the best g already queued for that cell (it
could only be popped after the cell closed), and on a bit-exact tie of g it keeps one entry
with the smaller path (rewriting that queued entry's parent, which nothing points to yet, since
only popped entries become parents). The heap therefore never holds two entries with the same
(f, g, cell), and the path comparison is needed only at those ties, where it walks both parent
chains. ``tests/paper_reference.py`` implements the rules literally; the tests compare the two.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .directions import rule_code
from .errors import NoPathError
from .expert import _COST, _DX, _DY, _cell, _occ, legal


def scratch_sizes(height: int, width: int) -> tuple[int, int]:
    """(ncell, cap) for a grid of ``height`` x ``width`` cells: per-cell arrays hold ``ncell``
    values, entry and heap arrays ``cap = 8 * ncell + 1`` (at most one push per legal move of
    each closed cell, plus the start)."""
    ncell = height * width
    return ncell, 8 * ncell + 1


@njit(cache=True)
def paper_scratch(ncell):
    """Scratch arrays of :func:`paper_search` for grids of ``ncell`` cells, reusable across calls
    (callable from Python and from numba code): ``(cell_g, cell_e, ent_f, ent_g, ent_cell,
    ent_par, ent_dep, heap)``."""
    cap = 8 * ncell + 1
    return (np.empty(ncell), np.empty(ncell, dtype=np.int64),
            np.empty(cap), np.empty(cap), np.empty(cap, dtype=np.int64),
            np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64))


@njit(cache=True, inline="always")
def _before(ent_f, ent_g, ent_cell, a, b):
    """Heap order of entries a, b: (f, g, cell) — never all equal for two queued entries; the
    entry index is a last, unused, resort that keeps the order total."""
    if ent_f[a] != ent_f[b]:
        return ent_f[a] < ent_f[b]
    if ent_g[a] != ent_g[b]:
        return ent_g[a] < ent_g[b]
    if ent_cell[a] != ent_cell[b]:
        return ent_cell[a] < ent_cell[b]
    return a < b


@njit(cache=True, inline="always")
def _push(heap, n, ent_f, ent_g, ent_cell, e):
    i = n
    while i > 0:
        p = (i - 1) >> 1
        q = heap[p]
        if _before(ent_f, ent_g, ent_cell, e, q):
            heap[i] = q
            i = p
        else:
            break
    heap[i] = e
    return n + 1


@njit(cache=True, inline="always")
def _pop(heap, n, ent_f, ent_g, ent_cell):
    top = heap[0]
    n -= 1
    last = heap[n]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and _before(ent_f, ent_g, ent_cell, heap[c + 1], heap[c]):
            c += 1
        if _before(ent_f, ent_g, ent_cell, heap[c], last):
            heap[i] = heap[c]
            i = c
        else:
            break
    heap[i] = last
    return top, n


@njit(cache=True)
def _path_less(ent_cell, ent_par, ent_dep, a, b, c):
    """Whether path(a) + [c] < path(b) + [c] (Python list order of the cells' paper keys), where
    a != b are popped entries and c is a cell on neither path (it is not closed yet)."""
    da = ent_dep[a]
    db = ent_dep[b]
    child = a
    if da > db:
        while ent_dep[a] > db:
            child = a
            a = ent_par[a]
        if a == b:  # path(b) is a prefix of path(a): position db + 1 holds cell(child) vs c
            return ent_cell[child] < c
    elif db > da:
        while ent_dep[b] > da:
            child = b
            b = ent_par[b]
        if a == b:  # path(a) is a prefix of path(b): c vs cell(child)
            return c < ent_cell[child]
    # Equal depths, different entries: the first difference from the start is just below the
    # deepest common ancestor (popped entries and their cells correspond one to one).
    la = a
    lb = b
    while a != b:
        la = a
        lb = b
        a = ent_par[a]
        b = ent_par[b]
    return ent_cell[la] < ent_cell[lb]


@njit(cache=True)
def paper_search(occ, sx, sy, gx, gy, rule, cell_g, cell_e, ent_f, ent_g, ent_cell, ent_par,
                 ent_dep, heap, path_x, path_y):
    """The paper's A* from (sx, sy) to (gx, gy) on ``occ`` [y, x] (True = blocked), legality by
    ``rule`` (0 free, 1 no-corner-cut). Writes the path start..goal (both included) as gridnav
    (x, y) cells into ``path_x``/``path_y`` (length >= the path's, ``ncell`` always suffices) and
    returns its number of cells, or -1 when the goal is unreachable. Start and goal must be free
    cells inside the grid (not checked here).

    Scratch (see :func:`paper_scratch`, sizes :func:`scratch_sizes`): ``cell_g`` float64[ncell]
    (best queued g; -1 once closed), ``cell_e`` int64[ncell] (that entry); entry arrays
    ``ent_f``, ``ent_g`` float64[cap] and ``ent_cell``, ``ent_par``, ``ent_dep`` int64[cap];
    ``heap`` int64[cap]. Cells are numbered by their paper key ``x * height + paper_y``, whose
    integer order is the lexicographic order on (x, paper_y).
    """
    h, w = occ.shape
    for k in range(h * w):
        cell_g[k] = np.inf
    s = sx * h + (h - 1 - sy)
    goal = gx * h + (h - 1 - gy)
    ent_f[0] = math.sqrt(float((sx - gx) * (sx - gx) + (sy - gy) * (sy - gy)))
    ent_g[0] = 0.0
    ent_cell[0] = s
    ent_par[0] = -1
    ent_dep[0] = 0
    cell_g[s] = 0.0
    cell_e[s] = 0
    heap[0] = 0
    n = 1
    m = 1
    while n > 0:
        e, n = _pop(heap, n, ent_f, ent_g, ent_cell)
        u = ent_cell[e]
        if cell_g[u] < 0.0:  # closed
            continue
        cell_g[u] = -1.0
        if u == goal:
            k = ent_dep[e]
            length = k + 1
            while e >= 0:
                c = ent_cell[e]
                path_x[k] = c // h
                path_y[k] = h - 1 - c % h
                k -= 1
                e = ent_par[e]
            return length
        ux = u // h
        uy = h - 1 - u % h
        gu = ent_g[e]
        for i in range(8):
            if not legal(occ, ux, uy, i, rule):
                continue
            v = u + _DX[i] * h - _DY[i]
            bg = cell_g[v]
            if bg < 0.0:  # closed: the entry would be popped and skipped
                continue
            ng = gu + _COST[i]
            if ng < bg:
                vx = ux + _DX[i]
                vy = uy + _DY[i]
                ent_g[m] = ng
                ent_f[m] = ng + math.sqrt(float((vx - gx) * (vx - gx) + (vy - gy) * (vy - gy)))
                ent_cell[m] = v
                ent_par[m] = e
                ent_dep[m] = ent_dep[e] + 1
                cell_g[v] = ng
                cell_e[v] = m
                n = _push(heap, n, ent_f, ent_g, ent_cell, m)
                m += 1
            elif ng == bg:
                b = cell_e[v]
                if _path_less(ent_cell, ent_par, ent_dep, e, ent_par[b], v):
                    ent_par[b] = e
                    ent_dep[b] = ent_dep[e] + 1
    return -1


class PaperWorkspace:
    """Scratch and path arrays for :func:`paper_search` on grids of ``ncell`` cells."""

    def __init__(self, ncell: int):
        self.scratch = paper_scratch(ncell)
        self.path_x = np.empty(ncell, dtype=np.int64)
        self.path_y = np.empty(ncell, dtype=np.int64)

    def arrays(self):
        """The arguments of :func:`paper_search` after ``rule``."""
        return (*self.scratch, self.path_x, self.path_y)


def paper_astar(occupancy, start, goal, diagonal: str = "free") -> np.ndarray:
    """The paper's expert path from ``start`` to ``goal`` -> int64 (K, 2) array of gridnav (x, y)
    cells, both ends included. ``occupancy`` is [y, x], True = blocked.

    Raises :class:`NoPathError` when the goal cannot be reached under ``diagonal``, ValueError
    when start or goal lies outside the grid or on a blocked cell.
    """
    occ = _occ(occupancy)
    sx, sy = _cell(occ, start, "start")
    gx, gy = _cell(occ, goal, "goal")
    ws = PaperWorkspace(occ.size)
    n = paper_search(occ, sx, sy, gx, gy, rule_code(diagonal), *ws.arrays())
    if n < 0:
        raise NoPathError(f"no path from {(sx, sy)} to {(gx, gy)} under diagonal rule {diagonal!r}")
    return np.stack([ws.path_x[:n], ws.path_y[:n]], axis=1)
