"""The paper's A* expert: the tie-breaking of the paper's published generator, in gridnav's frame.

The rules:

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
So the kernel skips a push to a closed cell or with a g larger than the best g already queued
for that cell (either could only be popped after the cell closed, and be skipped), and on a bit-exact tie of g it keeps one entry
with the smaller path (rewriting that queued entry's parent, which nothing points to yet, since
only popped entries become parents). The heap therefore never holds two entries with the same
(f, g, cell), and the path comparison is needed only at those ties, where it walks both parent
chains. ``tests/paper_reference.py`` implements the rules literally; the tests compare the two.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .directions import rule_code
from .errors import NoPathError
from .expert import _COST, _DX, _DY, _dist, cuts_a_corner, optimal_mask_at
from .validate import check_cell, check_grid


def scratch_sizes(height: int, width: int) -> tuple[int, int]:
    """(npad, cap) for a grid of ``height`` x ``width`` cells: per-cell arrays cover the grid
    with a one-cell border, ``npad = (height + 2) * (width + 2)``; entry and heap arrays hold
    ``cap = 8 * height * width + 1`` rows (at most one push per legal move of each closed cell,
    plus the start)."""
    return (height + 2) * (width + 2), 8 * height * width + 1


@njit(cache=True)
def paper_scratch(height, width):
    """Scratch arrays of :func:`paper_search` for ``height`` x ``width`` grids, reusable across
    calls (callable from Python and from numba code): ``(cell_g, cell_e, ent, hkey, hidx)``,
    sized by :func:`scratch_sizes`."""
    npad = (height + 2) * (width + 2)
    cap = 8 * height * width + 1
    return (np.empty(npad), np.empty(npad, dtype=np.int64),
            np.empty((cap, 3), dtype=np.int64), np.empty((cap, 2)), np.empty((cap, 2), dtype=np.int64))


@njit(cache=True, inline="always")
def _before(f, g, c, hkey, hidx, j):
    """Whether key (f, g, c) comes before heap row j's. Two queued entries never tie on all
    three (see the module docstring)."""
    fj = hkey[j, 0]
    if f != fj:
        return f < fj
    gj = hkey[j, 1]
    if g != gj:
        return g < gj
    return c < hidx[j, 0]


@njit(cache=True, inline="always")
def _push(hkey, hidx, n, f, g, c, e):
    i = n
    while i > 0:
        p = (i - 1) >> 1
        if _before(f, g, c, hkey, hidx, p):
            hkey[i, 0] = hkey[p, 0]
            hkey[i, 1] = hkey[p, 1]
            hidx[i, 0] = hidx[p, 0]
            hidx[i, 1] = hidx[p, 1]
            i = p
        else:
            break
    hkey[i, 0] = f
    hkey[i, 1] = g
    hidx[i, 0] = c
    hidx[i, 1] = e
    return n + 1


@njit(cache=True, inline="always")
def _pop(hkey, hidx, n):
    """Remove the heap's first row (read it before calling); returns the new size."""
    n -= 1
    f = hkey[n, 0]
    g = hkey[n, 1]
    c = hidx[n, 0]
    e = hidx[n, 1]
    i = 0
    while True:
        j = 2 * i + 1
        if j >= n:
            break
        if j + 1 < n and not _before(hkey[j, 0], hkey[j, 1], hidx[j, 0], hkey, hidx, j + 1):
            j += 1
        if _before(f, g, c, hkey, hidx, j):
            break
        hkey[i, 0] = hkey[j, 0]
        hkey[i, 1] = hkey[j, 1]
        hidx[i, 0] = hidx[j, 0]
        hidx[i, 1] = hidx[j, 1]
        i = j
    hkey[i, 0] = f
    hkey[i, 1] = g
    hidx[i, 0] = c
    hidx[i, 1] = e
    return n


@njit(cache=True)
def _path_less(ent, a, b, c):
    """Whether path(a) + [c] < path(b) + [c] (Python list order of the cells' keys), where
    a != b are popped entries and c is a cell on neither path (it is not closed yet).
    ``ent[e] = (cell, parent entry, depth)``."""
    da = ent[a, 2]
    db = ent[b, 2]
    child = a
    if da > db:
        while ent[a, 2] > db:
            child = a
            a = ent[a, 1]
        if a == b:  # path(b) is a prefix of path(a): position db + 1 holds cell(child) vs c
            return ent[child, 0] < c
    elif db > da:
        while ent[b, 2] > da:
            child = b
            b = ent[b, 1]
        if a == b:  # path(a) is a prefix of path(b): c vs cell(child)
            return c < ent[child, 0]
    # Equal depths, different entries: the first difference from the start is just below the
    # deepest common ancestor (popped entries and their cells correspond one to one).
    la = a
    lb = b
    while a != b:
        la = a
        lb = b
        a = ent[a, 1]
        b = ent[b, 1]
    return ent[la, 0] < ent[lb, 0]


@njit(cache=True)
def paper_search(occ, sx, sy, gx, gy, rule, cell_g, cell_e, ent, hkey, hidx, path_x, path_y,
                 dist=None, exact=None):
    """The paper's A* from (sx, sy) to (gx, gy) on ``occ`` [y, x] (True = blocked), legality by
    ``rule`` (0 free, 1 no-corner-cut). Writes the path start..goal (both included) as gridnav
    (x, y) cells into ``path_x``/``path_y`` (int64, ``height * width`` always suffices) and
    returns its number of cells, or -1 when the goal is unreachable. Start and goal must be free
    cells inside the grid (not checked here).

    With ``dist`` and ``exact`` (float64 / bool [h*w], c = y*w + x: the goal's cost-to-go,
    exact where ``exact``, e.g. a finished complete :func:`gridnav.expert.search_kernel`) the
    search pushes only optimal moves (:func:`gridnav.expert.optimal_mask_at`), with the same
    result: the entry a cell on an optimal path is first popped with comes from an optimal move
    (any other entry for it has a g larger by far more than float64 error, and the
    optimal one is queued before it would pop), entries of other cells never lead to the goal,
    and dropping entries does not change the order of the others (the key is a total order).
    So only the cells of optimal paths are expanded. The goal must be reachable.

    Scratch (see :func:`paper_scratch`, sizes :func:`scratch_sizes`), contents need not survive
    between calls: ``cell_g`` float64[npad] (best queued g; -1 once closed, on blocked cells
    and on the border), ``cell_e`` int64[npad] (that entry), ``ent`` int64[cap, 3] (cell,
    parent entry, depth), ``hkey`` float64[cap, 2] (f, g) and ``hidx`` int64[cap, 2] (cell,
    entry): the binary heap. Cells are numbered ``(x + 1) * (height + 2) + paper_y + 1`` on the
    grid with a blocked border, so that their integer order is the lexicographic order on
    (x, paper_y).
    """
    _paper_init(occ, cell_g)
    return _paper_run(occ, sx, sy, gx, gy, rule, cell_g, cell_e, ent, hkey, hidx, path_x, path_y,
                      dist, exact, False, None)


@njit(cache=True)
def _paper_init(occ, cell_g):
    """``cell_g`` for a search without a distance field: -1 on blocked cells and on the border,
    inf on free cells."""
    h, w = occ.shape
    hp = h + 2
    for k in range(hp * (w + 2)):
        cell_g[k] = -1.0
    for y in range(h):
        for x in range(w):
            cell_g[(x + 1) * hp + h - y] = -1.0 if occ[y, x] else np.inf


@njit(cache=True)
def paper_clean(cell_g):
    """Put ``cell_g`` in the state :func:`paper_search_optimal` starts from and leaves behind:
    inf everywhere."""
    cell_g[:] = np.inf


@njit(cache=True)
def paper_search_optimal(occ, sx, sy, gx, gy, rule, cell_g, cell_e, ent, hkey, hidx, path_x, path_y,
                         dist, exact, masks):
    """:func:`paper_search` with a distance field, for many calls in a row: ``cell_g`` must be
    inf everywhere on entry (:func:`paper_clean` once), and is left so (only the cells this
    search touched are reset, instead of every cell being initialised). The moves pushed are
    the optimal ones, which are legal (in the grid, onto free cells), so blocked cells and the
    border need no marking. ``masks`` (int64 [h*w], c = y*w + x) receives the optimal-move
    mask (:func:`gridnav.expert.optimal_mask_at`) of every cell the search expands, which
    includes every cell of the returned path but the goal."""
    return _paper_run(occ, sx, sy, gx, gy, rule, cell_g, cell_e, ent, hkey, hidx, path_x, path_y,
                      dist, exact, True, masks)


@njit(cache=True)
def _paper_run(occ, sx, sy, gx, gy, rule, cell_g, cell_e, ent, hkey, hidx, path_x, path_y, dist, exact,
               reset, masks):
    """The search of :func:`paper_search` on an initialised ``cell_g``; with ``reset``, the
    cells it touched (every entry's cell) are put back to inf before it returns; ``masks``
    (or None) receives each expanded cell's optimal-move mask (with ``dist`` only)."""
    h, w = occ.shape
    hp = h + 2
    s = (sx + 1) * hp + h - sy
    goal = (gx + 1) * hp + h - gy
    ent[0, 0] = s
    ent[0, 1] = -1
    ent[0, 2] = 0
    cell_g[s] = 0.0
    cell_e[s] = 0
    n = _push(hkey, hidx, 0, _dist(sx - gx, sy - gy), 0.0, s, 0)
    m = 1
    while n > 0:
        gu = hkey[0, 1]
        u = hidx[0, 0]
        e = hidx[0, 1]
        n = _pop(hkey, hidx, n)
        if cell_g[u] < 0.0:  # closed
            continue
        cell_g[u] = -1.0
        if u == goal:
            k = ent[e, 2]
            length = k + 1
            while e >= 0:
                c = ent[e, 0]
                path_x[k] = c // hp - 1
                path_y[k] = h - c % hp
                k -= 1
                e = ent[e, 1]
            if reset:
                for k in range(m):
                    cell_g[ent[k, 0]] = np.inf
            return length
        ux = u // hp - 1
        uy = h - u % hp
        du = ent[e, 2] + 1
        allowed = 0xFF
        if dist is not None:
            allowed = optimal_mask_at(occ, dist, exact, ux, uy, rule)
            if masks is not None:
                masks[uy * w + ux] = allowed
        for i in range(8):
            if not (allowed >> i) & 1:
                continue
            v = u + _DX[i] * hp - _DY[i]
            bg = cell_g[v]
            if bg < 0.0:  # blocked, outside, or closed (such an entry would pop and be skipped)
                continue
            vx = ux + _DX[i]
            vy = uy + _DY[i]
            if cuts_a_corner(occ, ux, uy, vx, vy, rule):  # both sides lie inside, as v does
                continue
            ng = gu + _COST[i]
            if ng < bg:
                ent[m, 0] = v
                ent[m, 1] = e
                ent[m, 2] = du
                cell_g[v] = ng
                cell_e[v] = m
                f = ng + _dist(vx - gx, vy - gy)
                n = _push(hkey, hidx, n, f, ng, v, m)
                m += 1
            elif ng == bg:
                b = cell_e[v]
                if _path_less(ent, e, ent[b, 1], v):
                    ent[b, 1] = e
                    ent[b, 2] = du
    if reset:
        for k in range(m):
            cell_g[ent[k, 0]] = np.inf
    return -1


class PaperWorkspace:
    """Scratch and path arrays for :func:`paper_search` on ``height`` x ``width`` grids."""

    def __init__(self, height: int, width: int):
        self.scratch = paper_scratch(height, width)
        self.path_x = np.empty(height * width, dtype=np.int64)
        self.path_y = np.empty(height * width, dtype=np.int64)

    def arrays(self):
        """The arguments of :func:`paper_search` after ``rule``."""
        return (*self.scratch, self.path_x, self.path_y)


def paper_astar(occupancy, start, goal, diagonal: str = "free") -> np.ndarray:
    """The paper's expert path from ``start`` to ``goal`` -> int64 (K, 2) array of gridnav (x, y)
    cells, both ends included. ``occupancy`` is [y, x], True = blocked.

    Raises :class:`NoPathError` when the goal cannot be reached under ``diagonal``, ValueError
    when start or goal lies outside the grid or on a blocked cell.
    """
    occ = check_grid("occupancy", occupancy)
    sx, sy = check_cell("start", start, occ)
    gx, gy = check_cell("goal", goal, occ)
    ws = PaperWorkspace(*occ.shape)
    n = paper_search(occ, sx, sy, gx, gy, rule_code(diagonal), *ws.arrays())
    if n < 0:
        raise NoPathError(f"no path from {(sx, sy)} to {(gx, gy)} under diagonal rule {diagonal!r}")
    return np.stack([ws.path_x[:n], ws.path_y[:n]], axis=1)
