"""The compiled kernels of :class:`gridnav.maps.MapSampler`: a map's free cells, their
connected components under a move rule, and the cells far enough from a goal, in memory that
stays at a few bytes a free cell on the largest maps."""

from __future__ import annotations

import numpy as np
from numba import njit

from .expert import _DX, _DY, legal


@njit(cache=True)
def components(occ, rule, labels, stack):
    """Label every free cell (``labels[y*w + x]``) with its connected component under move rule
    ``rule`` (-1 at blocked cells): a cell reaches another iff they share a label, the moves of
    both rules being symmetric. Returns the number of components."""
    h, w = occ.shape
    for c in range(h * w):
        labels[c] = -1
    n = 0
    for c0 in range(h * w):
        if labels[c0] >= 0 or occ[c0 // w, c0 % w]:
            continue
        labels[c0] = n
        stack[0] = c0
        top = 1
        while top > 0:
            top -= 1
            u = stack[top]
            ux = u % w
            uy = u // w
            for i in range(8):
                if legal(occ, ux, uy, i, rule):
                    v = (uy + _DY[i]) * w + ux + _DX[i]
                    if labels[v] < 0:
                        labels[v] = n
                        stack[top] = v
                        top += 1
        n += 1
    return n


@njit(cache=True)
def free_cells(occ):
    """The flat indices (y * w + x, ascending, int32) of the free cells of ``occ``."""
    o = occ.ravel()
    n = 0
    for c in range(o.size):
        n += not o[c]
    out = np.empty(n, dtype=np.int32)
    k = 0
    for c in range(o.size):
        if not o[c]:
            out[k] = c
            k += 1
    return out


@njit(cache=True)
def component_order(lab, count):
    """(order, first): the free cells (indices into ``lab``) sorted by component, stably, and
    where each of the ``count`` components starts in it (``first[count]`` = the cells)."""
    first = np.zeros(count + 1, dtype=np.int64)
    for i in range(lab.size):
        first[lab[i] + 1] += 1
    for c in range(count):
        first[c + 1] += first[c]
    pos = first[:count].copy()
    order = np.empty(lab.size, dtype=np.int32)
    for i in range(lab.size):
        order[pos[lab[i]]] = i
        pos[lab[i]] += 1
    return order, first


@njit(cache=True)
def far_cell(flat, members, w, gx, gy, least2, j):
    """Among the free cells ``flat[members]``, those other than (gx, gy) whose squared distance
    from it is at least ``least2``: with ``j`` = -1 how many there are, else the j-th of them (in
    ``members`` order) as a flat index."""
    n = 0
    for m in members:
        c = np.int64(flat[m])
        dx, dy = c % w - gx, c // w - gy
        d2 = dx * dx + dy * dy
        if d2 > 0 and d2 >= least2:
            if n == j:
                return c
            n += 1
    return n
