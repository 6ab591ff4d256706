"""``mapping``: plan on the map the robot has built from its own rays, replanned every step.

The robot keeps a belief map (:class:`gridnav.policies.beliefs.BeliefMaps`: what its rays have
shown free or blocked; unknown cells assumed free, the free-space assumption of planning in
unknown terrain) and at every step runs the expert's A* (:func:`gridnav.expert.search_kernel`,
the same tie-breaking) from its cell to the goal on that map, under the evaluation's diagonal
rule, and takes the path's first move. Replanning from scratch on a 20 x 20 map takes tens of
microseconds, so an incremental planner (D* Lite) would buy nothing measurable here.

When the believed map cuts the goal off (noisy readings in physics can wall it in), the blocked
evidence of that episode is forgotten and the search runs again; if even the empty map has no
path, the move closest in bearing to the goal among the neighbours its rays show free is taken.
The goal cell comes from the first observation (cell + distance and bearing), never the world.
"""

from __future__ import annotations

import numpy as np

from ..directions import closest_to_bearing, from_delta, rule_code
from ..expert import Workspace, search_kernel
from ..legality import free_neighbour_mask
from ..policy import Policy
from .beliefs import BeliefMaps, arena_shape, goal_cells, readings


class MappingPolicy(Policy):
    """A* on the robot's own optimistic occupancy map, replanned at every step.

    ``avoid_recent``: the robot's last this many cells (before the current one) are treated as
    blocked when a path exists without them, so it backs out of a dead end by another way
    where there is one (written for the paper's loop rule, which no longer applies to a
    policy with memory; kept so that the policy's moves stay as they were); 0 plans on the
    belief map alone."""

    name = "mapping"
    memoryless = False  # its belief map is the episode's past (no loop rule)

    def __init__(self, avoid_recent: int = 4):
        self.avoid_recent = int(avoid_recent)

    def reset(self, worlds, diagonal, first_index=0):
        self._recent = [[] for _ in worlds]
        self._rule = rule_code(diagonal)
        self._shape = arena_shape(worlds)
        self.maps = BeliefMaps(len(worlds), self._shape)
        self._goals = np.full((len(worlds), 2), -1, dtype=np.int64)
        self._ws = Workspace(self._shape[0] * self._shape[1])

    def observe(self, obs, episodes) -> None:
        """Fold the rows into the belief maps (and learn each new episode's goal cell)."""
        episodes = np.asarray(episodes, dtype=np.int64)
        new = self._goals[episodes, 0] < 0
        if new.any():
            self._goals[episodes[new]] = goal_cells(obs)[new]
        self.maps.update(obs, episodes)
        if self.avoid_recent:
            for e, x, y in zip(episodes, obs["cell_x"], obs["cell_y"]):
                r = self._recent[e]
                r.append((int(x), int(y)))
                del r[:-(self.avoid_recent + 1)]

    def plan(self, obs, episodes) -> np.ndarray:
        """The first move of the A* path on each row's believed map (no update)."""
        episodes = np.asarray(episodes, dtype=np.int64)
        xs = np.asarray(obs["cell_x"], dtype=np.int64)
        ys = np.asarray(obs["cell_y"], dtype=np.int64)
        out = np.zeros(len(episodes), dtype=np.int64)
        fallback = []
        h, w = self._shape
        for k, e in enumerate(episodes):
            sx, sy = int(xs[k]), int(ys[k])
            gx, gy = (int(v) for v in self._goals[e])
            if (sx, sy) == (gx, gy) or not (0 <= gx < w and 0 <= gy < h):
                fallback.append(k)
                continue
            nxt = self._first_move(e, sx, sy, gx, gy, avoid=True)
            if nxt < 0:
                nxt = self._first_move(e, sx, sy, gx, gy)
            if nxt < 0:
                self.maps.forget_blocked(int(e))
                nxt = self._first_move(e, sx, sy, gx, gy)
            if nxt < 0:
                fallback.append(k)
                continue
            out[k] = from_delta(nxt % w - sx, nxt // w - sy)
        if fallback:
            f = np.array(fallback)
            masks = free_neighbour_mask(readings(obs)[f], self._rule)
            out[f] = closest_to_bearing(masks, np.asarray(obs["goal_direction"], dtype=np.float64)[f])
        return out

    def _first_move(self, e, sx, sy, gx, gy, avoid=False) -> int:
        occ = self.maps.occupancy(int(e))
        if avoid:
            if not self.avoid_recent:
                return -1
            for x, y in self._recent[e][:-1]:
                occ[y, x] = True
        occ[sy, sx] = False
        occ[gy, gx] = False
        cost = search_kernel(occ, sx, sy, gx, gy, self._rule, False, *self._ws.arrays())
        if not cost < np.inf:
            return -1
        return int(self._ws.parent[sy * self._shape[1] + sx])

    def act(self, obs, episodes):
        self.observe(obs, episodes)
        return self.plan(obs, episodes)


__all__ = ["MappingPolicy", "free_neighbour_mask"]
