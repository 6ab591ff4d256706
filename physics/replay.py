"""The A* expert in physics: replaying grid paths move by move through a PhysicsWorld.

Under ``free`` a diagonal move may squeeze past a blocked orthogonal neighbour; the circular
agent cannot pass that shared corner, so such a move collides. Under ``no-corner-cut`` every
move of an optimal path arrives (tested). A replay stops at the first move that does not
arrive, since the rest of the path starts from a cell the agent is not on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gridnav.backend import Outcome
from gridnav.directions import DX, DY, STEP_LENGTH, from_delta, rule_code
from gridnav.errors import ConfigError, NoPathError
from gridnav.expert import astar

from .world import PhysicsWorld


@dataclass(frozen=True)
class Replay:
    """One expert path driven through the physics world."""

    rule: str
    """Diagonal rule the path was planned under."""
    path: tuple[tuple[int, int], ...] | None
    """The planned cells, start to goal (None: no path under ``rule``)."""
    outcomes: tuple[Outcome, ...] = ()
    """One per executed move; the last one is the first that did not arrive, if any."""

    @property
    def has_path(self) -> bool:
        return self.path is not None

    @property
    def completed(self) -> bool:
        """Every move arrived and the agent stands on the goal."""
        return (self.path is not None and len(self.outcomes) == len(self.path) - 1
                and all(o.status == "arrived" for o in self.outcomes))

    @property
    def failed_move(self) -> int | None:
        """Index of the move that did not arrive (None when none failed)."""
        for k, o in enumerate(self.outcomes):
            if o.status != "arrived":
                return k
        return None

    @property
    def sim_time(self) -> float:
        return float(sum(o.sim_time for o in self.outcomes))

    @property
    def optimal_length(self) -> float:
        """Length of the planned path, world units (1 per axis move, sqrt 2 per diagonal)."""
        if self.path is None:
            return math.nan
        return float(sum(STEP_LENGTH[a] for a in path_actions(self.path)))

    @property
    def travelled(self) -> float:
        """Length of the agent's continuous trajectory over every executed move (returns after a
        failed move included), world units."""
        return float(sum(np.hypot(*np.diff(np.asarray(o.trajectory), axis=0).T).sum()
                         for o in self.outcomes if len(o.trajectory) > 1))

    @property
    def spl(self) -> float:
        """Success weighted by path length: completed x optimal / max(travelled, optimal)
        (NaN without a path)."""
        if self.path is None:
            return math.nan
        lo = self.optimal_length
        return float(self.completed) * (lo / max(self.travelled, lo) if lo > 0 else 1.0)

    @property
    def contacts(self) -> int:
        """Contacts the agent made over the replay (0 on a backend that reports none)."""
        return sum(len(getattr(o, "contacts", ())) for o in self.outcomes)


def path_actions(path) -> list[int]:
    """The move indices leading along ``path`` (consecutive cells must be 8-neighbours)."""
    actions = []
    for (x0, y0), (x1, y1) in zip(path[:-1], path[1:]):
        try:
            actions.append(from_delta(int(x1) - int(x0), int(y1) - int(y0)))
        except ValueError:
            raise ConfigError("path", ((x0, y0), (x1, y1)), "consecutive cells that are 8-neighbours") from None
    return actions


def is_squeeze(occupancy, cell, action: int) -> bool:
    """Whether move ``action`` from ``cell`` is legal under ``free`` but not ``no-corner-cut``:
    a diagonal into a free cell past a blocked orthogonal neighbour."""
    x, y = int(cell[0]), int(cell[1])
    dx, dy = int(DX[action]), int(DY[action])
    h, w = occupancy.shape
    nx, ny = x + dx, y + dy
    if not (dx and dy) or not (0 <= nx < w and 0 <= ny < h) or occupancy[ny, nx]:
        return False
    return bool(occupancy[y, nx] or occupancy[ny, x])


def replay_path(pw: PhysicsWorld, path, rule: str = "free", stop_on_failure: bool = True) -> Replay:
    """Reset the agent on ``path[0]`` and step along the path. With ``stop_on_failure`` (the
    default) the replay ends at the first move that does not arrive; otherwise it goes on from
    wherever the agent is, using the path's moves as they were planned."""
    rule_code(rule)
    path = tuple((int(x), int(y)) for x, y in path)
    if not path:
        raise ConfigError("path", path, "at least one cell")
    actions = path_actions(path)
    pw.reset(path[0])
    outcomes = []
    for a in actions:
        out = pw.step(a)
        outcomes.append(out)
        if out.status != "arrived" and stop_on_failure:
            break
    return Replay(rule, path, tuple(outcomes))


def expert_replay(pw: PhysicsWorld, rule: str = "no-corner-cut") -> Replay:
    """Plan A* from the world's start to its goal under ``rule`` and replay it; a world with no
    path under ``rule`` gives a Replay whose ``path`` is None."""
    rule_code(rule)
    world = pw.world
    try:
        path = astar(world.occupancy, world.start, world.goal, rule)
    except NoPathError:
        return Replay(rule, None)
    return replay_path(pw, path, rule)
