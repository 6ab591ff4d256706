"""A slow, literal implementation of the paper's A* expert (issue 10's rules), for the tests.

Plain Python, no numba, no gridnav kernels: the grid is rebuilt in the paper's own frame
(``grid[y][x]``, y growing downward) and searched with ``heapq`` on the tuple keys
``(f, g, (x, y), path)``, ``path`` the list of (x, y) cells from the start to that cell, so that
Python's tuple and list comparison is the tie-break. Every neighbour is pushed (closed ones
too); a cell is closed when first popped; the goal is tested on pop.
"""

from __future__ import annotations

import heapq
import math

SQRT2 = math.sqrt(2.0)
# The 8 moves in the paper's frame (dy > 0 is south there); the order does not matter, the
# queue key is a total order.
PAPER_MOVES = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]


def to_paper_grid(occupancy):
    """gridnav's occupancy[y, x] (y north) -> the paper's grid[y][x] (y south), lists of bools."""
    h = len(occupancy)
    return [[bool(v) for v in occupancy[h - 1 - py]] for py in range(h)]


def legal(grid, x, y, dx, dy, diagonal):
    """Move (dx, dy) from (x, y) in the paper frame: target inside and free; with
    ``no-corner-cut`` a diagonal also needs both orthogonal neighbours free."""
    h, w = len(grid), len(grid[0])
    nx, ny = x + dx, y + dy
    if not (0 <= nx < w and 0 <= ny < h) or grid[ny][nx]:
        return False
    if diagonal == "no-corner-cut" and dx and dy and (grid[y][nx] or grid[ny][x]):
        return False
    return True


def paper_reference_path(occupancy, start, goal, diagonal="free"):
    """The paper's path from gridnav cell ``start`` to ``goal`` as a list of gridnav (x, y)
    cells, or None when the goal is unreachable."""
    grid = to_paper_grid(occupancy)
    h = len(grid)
    s = (start[0], h - 1 - start[1])
    t = (goal[0], h - 1 - goal[1])

    def heuristic(c):
        return math.sqrt((c[0] - t[0]) ** 2 + (c[1] - t[1]) ** 2)

    queue = [(heuristic(s), 0.0, s, [s])]
    closed = set()
    while queue:
        f, g, c, path = heapq.heappop(queue)
        if c in closed:
            continue
        closed.add(c)
        if c == t:
            return [(x, h - 1 - y) for x, y in path]
        for dx, dy in PAPER_MOVES:
            if legal(grid, c[0], c[1], dx, dy, diagonal):
                n = (c[0] + dx, c[1] + dy)
                ng = g + (SQRT2 if dx and dy else 1.0)
                heapq.heappush(queue, (ng + heuristic(n), ng, n, path + [n]))
    return None


def path_float_cost(path):
    """The float64 sum of a gridnav path's step costs, added from the start (the paper's g)."""
    g = 0.0
    for (x0, y0), (x1, y1) in zip(path[:-1], path[1:]):
        g += SQRT2 if x0 != x1 and y0 != y1 else 1.0
    return g
