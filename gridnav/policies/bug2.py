"""``bug2`` (Lumelsky and Stepanov 1987) on the grid, with the rays as contact sensing.

The m-line is the straight start-goal segment; a cell's ``side`` is its signed distance from
it and its ``progress`` the projection along it (cells). In *motion to goal* the robot takes
the m-line move: of the neighbours closer to the goal, the one nearest the line. When that move
is not legal (the ray in its direction reads 0, or under no-corner-cut a corner is blocked) the
cell is a *hit point* and the robot *follows the boundary*: Moore-neighbour tracing, i.e. from
the direction of the last blocked neighbour it turns to the first legal move, so it circles the
obstacle's boundary. The side is chosen at the hit point: the turn whose first move heads closer
to the goal's bearing (``choose_side``; Bug2 proper fixes one side). Two rules of the grid
version (both on by default; measured on 1,000 3-wall grid worlds of the development seeds 1
and 2, never the evaluation seed 0, with no loop rule: success 0.951 / 0.955 with neither,
0.964 / 0.976 with ``rehit`` alone, 0.979 / 0.972 with ``reverse_at_edge`` alone, 0.993 /
0.994 with both):

- ``rehit``: an m-line cell is one whose unit square the line crosses (``|side| <= (|ux| +
  |uy|) / 2``, u the line's direction), or the line was crossed by the last move. Reaching one
  with more progress than the hit point, the robot leaves if the m-line move is legal, and
  otherwise takes it as a new hit point (Lumelsky and Stepanov's Bug2: each hit point lies
  further along the m-line than the last), with a fresh circuit record and side. Without it, a
  robot that squeezes diagonally round one blocked cell of a cluster comes back to its hit
  point and declares a reachable goal unreachable.
- ``reverse_at_edge``: when the boundary being followed reaches the arena's edge (the last
  blocked neighbour lies outside the arena, whose height and width the robot knows), the
  obstacle is fused with the edge and the way round lies the other way: the robot turns back
  once per hit point and follows the boundary in the other direction (its circuit record
  cleared). Without it, it follows the whole arena's edge round, past the 3x step cap.

It *leaves* the boundary at an m-line cell with more progress than the hit point, from which
the m-line move is legal. A repeated tracing state (cell and blocked direction: Jacob's stopping
criterion) means a whole circuit without a leave point: failure (the goal is unreachable); a
failed robot takes the move closest in bearing to the goal among its free neighbours. Hit points
advance strictly along the m-line and each boundary is followed at most once each way from a
hit point, so the robot still stops on every map: it reaches the goal or declares failure.

Only the robot's observations are used: its 8 readings (is each neighbour free?), its cell, its
goal features (the goal cell from the first observation) and the arena's height and width;
never the world's occupancy.
"""

from __future__ import annotations

import numpy as np

from ..directions import DX, DY, TIE_TOL, bearing_gap, closest_to_bearing, from_delta, rule_code
from ..legality import free_neighbour_mask
from ..policy import Policy
from ..portable import norm
from ..sensors import bearing
from .beliefs import arena_shape, goal_cells, readings


def line_cells(start, goal) -> list[tuple[int, int]]:
    """The 8-connected Bresenham cells from ``start`` to ``goal``, both included."""
    x0, y0 = int(start[0]), int(start[1])
    x1, y1 = int(goal[0]), int(goal[1])
    dx, dy = abs(x1 - x0), -abs(y1 - y0)
    sx, sy = (1 if x1 > x0 else -1), (1 if y1 > y0 else -1)
    err = dx + dy
    out = [(x0, y0)]
    while (x0, y0) != (x1, y1):
        e2 = 2 * err
        if e2 >= dy:
            err += dy
            x0 += sx
        if e2 <= dx:
            err += dx
            y0 += sy
        out.append((x0, y0))
    return out


class _Bug:
    """One episode's Bug2 state. Positions on the m-line are measured continuously: ``side`` is
    the signed perpendicular distance (cells) of a cell centre from the start-goal line and
    ``progress`` its projection along it (cells from the start). ``shape``: the arena's (height,
    width) in cells; None: no edge is known."""

    def __init__(self, start, goal, choose_side: bool = True, shape: tuple[int, int] | None = None,
                 rehit: bool = True, reverse_at_edge: bool = True):
        self.choose_side, self.shape, self.rehit, self.reverse_at_edge = choose_side, shape, rehit, reverse_at_edge
        self.reversed = False
        self.start = np.asarray(start, dtype=np.float64)
        d = np.asarray(goal, dtype=np.float64) - self.start
        self.length = float(norm(d[0], d[1]))
        self.unit = d / self.length if self.length > 0 else np.array([0.0, 1.0])
        self.half_width = 0.5 * (abs(self.unit[0]) + abs(self.unit[1])) if rehit else 0.5
        self.goal = tuple(int(v) for v in goal)
        self.following = False
        self.failed = False
        self.hit_progress = -np.inf
        self.back = 0  # direction of the last blocked neighbour (while following)
        self.seen: set = set()  # tracing states (cell, back) of the current boundary
        self.prev_side = 0.0

    def side(self, cell) -> float:
        v = np.asarray(cell, dtype=np.float64) - self.start
        return float(self.unit[0] * v[1] - self.unit[1] * v[0])

    def progress(self, cell) -> float:
        v = np.asarray(cell, dtype=np.float64) - self.start
        return float(self.unit @ v)

    def line_move(self, cell) -> int:
        """The m-line move from ``cell``: of the neighbours closer to the goal, the one nearest
        the line (then the one furthest along it, then the lower index)."""
        gx, gy = self.goal
        here = (gx - cell[0]) ** 2 + (gy - cell[1]) ** 2  # squared distances: exact integers
        best, key = -1, None
        for d in range(8):
            n = (cell[0] + int(DX[d]), cell[1] + int(DY[d]))
            if (gx - n[0]) ** 2 + (gy - n[1]) ** 2 >= here:
                continue
            k = (round(abs(self.side(n)), 9), -round(self.progress(n), 9), d)
            if key is None or k < key:
                best, key = d, k
        return best

    def on_line(self, cell) -> bool:
        """On the m-line: the line crosses the cell's unit square (``rehit``; else: within half
        a cell of the cell's centre), or it was crossed by the last move."""
        s = self.side(cell)
        crossed = s == 0.0 or (s > 0) != (self.prev_side > 0)
        return abs(s) <= self.half_width + 1e-9 or (crossed and abs(s) <= 1.5)

    def step(self, cell, legal: int, free: int | None = None) -> int:
        """The move from ``cell`` given the bitmasks of legal moves and of free neighbours
        (they differ under no-corner-cut); -1 after failure."""
        free = legal if free is None else free
        if self.failed:
            return -1
        if not self.following or (self.on_line(cell) and self.progress(cell) > self.hit_progress + 1e-9):
            d = self.line_move(cell)
            if d >= 0 and legal >> d & 1:
                self.following = False
                self.prev_side = self.side(cell)
                return d
            if not self.following or self.rehit:  # a hit point: follow the boundary from here
                self.following, self.hit_progress, self.seen = True, self.progress(cell), set()
                self.reversed = False
                self.back = d if d >= 0 else 0
                if free >> self.back & 1:  # a diagonal refused for its corner: trace from the corner's cell
                    self.back = next((c for c in ((d - 1) % 8, (d + 1) % 8) if not free >> c & 1), self.back)
                self.turn = self._choose_turn(cell, legal)
        self.prev_side = self.side(cell)
        if self.reverse_at_edge and not self.reversed and self._at_edge(cell):
            self.turn, self.reversed, self.seen = -self.turn, True, set()
        state = (cell, self.back)
        if state in self.seen:  # a whole circuit of this boundary without leaving it
            self.failed = True
            return -1
        self.seen.add(state)
        return self._trace(legal, free)

    turn = 1

    def _at_edge(self, cell) -> bool:
        """Whether the boundary being followed has reached the arena's edge here (the last
        blocked neighbour lies outside the arena)."""
        x, y = cell[0] + int(DX[self.back]), cell[1] + int(DY[self.back])
        return self.shape is not None and not (0 <= x < self.shape[1] and 0 <= y < self.shape[0])

    def _first_free(self, legal: int, turn: int) -> int:
        for k in range(1, 9):
            d = (self.back + turn * k) % 8
            if legal >> d & 1:
                return d
        return -1

    def _choose_turn(self, cell, legal: int) -> int:
        """1 (clockwise scan, obstacle on the left) or -1: the side whose first boundary move
        heads closer to the goal's bearing (ties clockwise); 1 when ``choose_side`` is off."""
        if not self.choose_side:
            return 1
        goal = float(bearing(self.goal[0] - cell[0], self.goal[1] - cell[1]))
        gaps = []
        for turn in (1, -1):
            d = self._first_free(legal, turn)
            gaps.append(bearing_gap(d, goal) if d >= 0 else np.inf)
        return 1 if gaps[0] <= gaps[1] + TIE_TOL else -1

    def _trace(self, legal: int, free: int) -> int:
        p = self.back  # the last blocked neighbour scanned
        for k in range(1, 9):
            d = (self.back + self.turn * k) % 8
            if not legal >> d & 1:
                if not free >> d & 1:
                    p = d
                continue
            # seen from the new cell, the last blocked neighbour is where its scan starts
            self.back = from_delta(int(DX[p] - DX[d]), int(DY[p] - DY[d]))
            return d
        self.failed = True  # boxed in: no legal move at all
        return -1


class Bug2Policy(Policy):
    """Bug2 for every episode of a batch (one small state machine each); ``choose_side``,
    ``rehit`` and ``reverse_at_edge`` as in the module's text (off: the earlier version)."""

    name = "bug2"
    memoryless = False  # its tracing state and m-line are the episode's past (no loop rule)

    def __init__(self, choose_side: bool = True, rehit: bool = True, reverse_at_edge: bool = True):
        self.choose_side, self.rehit, self.reverse_at_edge = choose_side, rehit, reverse_at_edge

    def reset(self, worlds, diagonal, first_index=0):
        self._rule = rule_code(diagonal)
        self._shape = arena_shape(worlds)
        self._bugs: list[_Bug | None] = [None] * len(worlds)

    def act(self, obs, episodes):
        episodes = np.asarray(episodes, dtype=np.int64)
        reads = readings(obs)
        legal = free_neighbour_mask(reads, self._rule)
        free = free_neighbour_mask(reads, 0)
        goals = goal_cells(obs)
        xs = np.asarray(obs["cell_x"], dtype=np.int64)
        ys = np.asarray(obs["cell_y"], dtype=np.int64)
        out = np.empty(len(episodes), dtype=np.int64)
        for k, e in enumerate(episodes):
            cell = (int(xs[k]), int(ys[k]))
            if self._bugs[e] is None:
                self._bugs[e] = _Bug(cell, tuple(goals[k]), self.choose_side, self._shape, self.rehit,
                                     self.reverse_at_edge)
            out[k] = self._bugs[e].step(cell, int(legal[k]), int(free[k]))
        lost = out < 0
        if lost.any():
            out[lost] = closest_to_bearing(legal[lost], np.asarray(obs["goal_direction"], dtype=np.float64)[lost])
        return out
