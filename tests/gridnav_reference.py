"""Independent reference implementations used by the core tests (plain Python / scipy).

Nothing here imports gridnav's kernels: the directions are spelled out again from docs/design.md so
that a mistake in ``gridnav.directions`` cannot hide itself.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

# docs/design.md: N, NE, E, SE, S, SW, W, NW as (dx, dy), x east, y north.
MOVES = [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)]
SQRT2 = math.sqrt(2.0)
COSTS = [SQRT2 if dx and dy else 1.0 for dx, dy in MOVES]


def ray_walk(occ, x, y):
    """Sensor readings at (x, y) by walking each ray cell by cell (occ indexed [y, x])."""
    h, w = occ.shape
    out = []
    for dx, dy in MOVES:
        n = 0
        cx, cy = x + dx, y + dy
        while 0 <= cx < w and 0 <= cy < h and not occ[cy][cx]:
            n += 1
            cx += dx
            cy += dy
        out.append(n)
    return out


def move_legal(occ, x, y, i, rule):
    """Move i from free (x, y) under rule 'free' or 'no-corner-cut'."""
    h, w = occ.shape
    dx, dy = MOVES[i]
    nx, ny = x + dx, y + dy
    if not (0 <= nx < w and 0 <= ny < h) or occ[ny, nx]:
        return False
    if rule == "no-corner-cut" and dx != 0 and dy != 0:
        if occ[y, nx] or occ[ny, x]:
            return False
    return True


def legal_masks(occ, rule):
    """legal[i][y, x]: move i from free cell (x, y) is allowed under ``rule`` (vectorised)."""
    h, w = occ.shape
    pad = np.ones((h + 2, w + 2), dtype=bool)  # outside the grid counts as blocked
    pad[1:-1, 1:-1] = occ
    out = []
    for dx, dy in MOVES:
        target = pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
        ok = ~occ & ~target
        if rule == "no-corner-cut" and dx != 0 and dy != 0:
            side_x = pad[1:1 + h, 1 + dx:1 + dx + w]  # cell (x + dx, y)
            side_y = pad[1 + dy:1 + dy + h, 1:1 + w]  # cell (x, y + dy)
            ok &= ~side_x & ~side_y
        out.append(ok)
    return out


def move_graph(occ, rule):
    """The directed move graph as a CSR matrix over cells c = y*w + x (edge u->v = legal move)."""
    h, w = occ.shape
    rows, cols, vals = [], [], []
    for i, ok in enumerate(legal_masks(occ, rule)):
        ys, xs = np.nonzero(ok)
        dx, dy = MOVES[i]
        rows.append(ys * w + xs)
        cols.append((ys + dy) * w + xs + dx)
        vals.append(np.full(len(ys), COSTS[i]))
    n = h * w
    return csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


def cost_to_go(occ, goal, rule):
    """Optimal cost from every cell to ``goal`` -> [y, x] (inf where blocked/unreachable),
    by scipy's Dijkstra on the reversed move graph (so no symmetry of the rules is assumed)."""
    h, w = occ.shape
    g = move_graph(occ, rule)
    d = dijkstra(g.T.tocsr(), directed=True, indices=goal[1] * w + goal[0])
    d = d.reshape(h, w)
    d[occ] = np.inf
    return d


def cost_from(occ, start, rule):
    """Optimal cost from ``start`` to every cell -> [y, x]."""
    h, w = occ.shape
    d = dijkstra(move_graph(occ, rule), directed=True, indices=start[1] * w + start[0])
    return d.reshape(h, w)


def optimal_mask_reference(occ, dist, rule, tol=1e-9):
    """Bitmask of moves m with cost(m) + D(target) == D(cell), from a reference distance field."""
    h, w = occ.shape
    dpad = np.full((h + 2, w + 2), np.inf)
    dpad[1:-1, 1:-1] = dist
    here = np.isfinite(dist) & ~occ & (dist != 0.0)
    out = np.zeros((h, w), dtype=np.int64)
    for i, ok in enumerate(legal_masks(occ, rule)):
        dx, dy = MOVES[i]
        target = dpad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
        with np.errstate(invalid="ignore"):
            hit = ok & here & (np.abs(COSTS[i] + target - dist) <= tol)
        out[hit] |= 1 << i
    return out


def random_occupancy(rng, size, prob):
    return rng.random((size, size)) < prob


def random_free_cell(rng, occ):
    free = np.argwhere(~occ)  # rows of (y, x)
    y, x = free[rng.integers(len(free))]
    return int(x), int(y)


def check_path(occ, path, start, goal, rule):
    """Assert every step of ``path`` is one legal move under ``rule``; return its cost."""
    assert tuple(path[0]) == tuple(start)
    assert tuple(path[-1]) == tuple(goal)
    cost = 0.0
    for (x0, y0), (x1, y1) in zip(path[:-1], path[1:]):
        i = MOVES.index((x1 - x0, y1 - y0))  # ValueError if not one of the 8 moves
        assert move_legal(occ, x0, y0, i, rule), f"illegal step {(x0, y0)} -> {(x1, y1)} under {rule}"
        cost += COSTS[i]
    return cost


# ----------------------------------------------------------------------------- episodes

def reference_bearing(dx, dy):
    """Clockwise-from-north angle of (dx, dy) in [0, 2*pi), with math.atan2."""
    a = math.atan2(dx, dy)
    if a < 0.0:
        a += 2.0 * math.pi
    return 0.0 if a >= 2.0 * math.pi else a


def reference_expert_move(occ, dist, cell, goal, rule):
    """docs/design.md's expert: of the optimal moves at ``cell`` (cost + D(target) == D(cell)), the one
    whose heading (i * 45 degrees clockwise from north) is nearest the goal bearing; ties within
    1e-12 rad to the lowest index; 0 when there is none."""
    x, y = cell
    b = reference_bearing(goal[0] - x, goal[1] - y)
    gaps = []
    for i, (dx, dy) in enumerate(MOVES):
        ok = move_legal(occ, x, y, i, rule) and abs(COSTS[i] + dist[y + dy, x + dx] - dist[y, x]) <= 1e-9
        gaps.append(abs((i * math.pi / 4 - b + math.pi) % (2 * math.pi) - math.pi) if ok else math.inf)
    best = min(gaps)
    if best == math.inf:
        return 0
    return next(i for i, g in enumerate(gaps) if g <= best + 1e-12)


def optimal_move_count(occ, dist, start, goal, rule):
    """Moves on an optimal path (all optimal paths have the same number: a + b*sqrt(2) fixes a, b)."""
    cell, n = tuple(start), 0
    while cell != tuple(goal):
        x, y = cell
        i = next(i for i, (dx, dy) in enumerate(MOVES)
                 if move_legal(occ, x, y, i, rule) and abs(COSTS[i] + dist[y + dy, x + dx] - dist[y, x]) <= 1e-9)
        cell, n = (x + MOVES[i][0], y + MOVES[i][1]), n + 1
    return n


def reference_episode(occ, start, goal, policy, rule="free", on_collision="end", loop_window=5,
                      step_cap_factor=3.0):
    """One grid episode, written plainly from docs/design.md and the EvalConfig docstrings.

    ``policy(obs)`` gets ``{"sensors": [8 ints], "distance_to_goal", "goal_direction", "cell"}`` and
    returns a move. An illegal move is a collision (the agent stays; the episode ends unless
    ``on_collision == "stay"``); arriving on the goal is a success; arriving on a cell among the
    last ``loop_window`` positions arrived at (the start included) is a loop; after
    ceil(step_cap_factor x optimal moves) steps it is a timeout.
    """
    start, goal = tuple(start), tuple(goal)
    dist = cost_to_go(occ, goal, rule)
    cap = math.ceil(step_cap_factor * optimal_move_count(occ, dist, start, goal, rule))
    cell, cells, actions, recent, length, outcome = start, [start], [], [start], 0.0, None
    while outcome is None:
        x, y = cell
        dx, dy = goal[0] - x, goal[1] - y
        a = int(policy({"sensors": ray_walk(occ, x, y), "distance_to_goal": math.hypot(dx, dy),
                        "goal_direction": reference_bearing(dx, dy), "cell": cell}))
        actions.append(a)
        if move_legal(occ, x, y, a, rule):
            cell = (x + MOVES[a][0], y + MOVES[a][1])
            length += COSTS[a]
            if cell == goal:
                outcome = "success"
            elif loop_window and cell in recent[-loop_window:]:
                outcome = "loop"
            recent.append(cell)
        elif on_collision == "end":
            outcome = "collision"
        cells.append(cell)
        if outcome is None and len(actions) >= cap:
            outcome = "timeout"
    return {"actions": actions, "cells": cells, "outcome": outcome, "path_length": length,
            "final_cost_to_go": float(dist[cell[1], cell[0]])}
