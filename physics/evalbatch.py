"""The physics backend's batch (:class:`gridnav.backend.BackendSpec`): a lockstep group of
evaluation episodes stepped together by :class:`physics.batched.BatchedSpace`, the engine of
the physics vector envs, instead of one :class:`physics.PhysicsWorld` each.

World ``k`` of the group is evaluation world ``indices[k]``, with the noise streams
``noise_streams(seed, indices[k])`` the scalar backend gives it, so an episode is the one that
backend drives, move for move and float for float (tested): the engine keeps one persistent
pymunk Space per world, inserted as a PhysicsWorld inserts its shapes, and runs the 8-move
controller in lockstep. What it does not record is each step's sub-step trajectory and contacts,
which is why the evaluation uses it only with ``EvalConfig.trace`` off (recordings and video
keep the scalar backend).
"""

from __future__ import annotations

import numpy as np

from gridnav.backend import STATUSES, Outcome, Singles
from gridnav.errors import ConfigError
from gridnav.inflation import InflatedWorld

from .batched import BatchedSpace
from .config import PhysicsConfig
from .world import noise_streams


class _Store:
    """The group's worlds as the engine reads them: ``occ`` [k, y, x], ``start``, ``goal`` [k, (x, y)]."""

    def __init__(self, worlds):
        self.occ = np.stack([w.occupancy for w in worlds])
        self.start = np.array([w.start for w in worlds], dtype=np.int64).reshape(-1, 2)
        self.goal = np.array([w.goal for w in worlds], dtype=np.int64).reshape(-1, 2)


class PhysicsBatch:
    """``worlds`` (square, of one size) in one :class:`BatchedSpace`, each agent on its start."""

    def __init__(self, worlds, config, seed: int, indices):
        physics = config.options if config.options is not None else PhysicsConfig()
        self._dt = physics.dt
        self._sim = BatchedSpace(physics, len(worlds), worlds[0].size, config.rays, _Store(worlds),
                                 discrete=True, pooled=False)
        self._sensor_rngs = []
        for k, (w, i) in enumerate(zip(worlds, indices)):
            sensor, actuation = noise_streams(seed, int(i))
            self._sim.start(k, k, w, actuation)
            self._sensor_rngs.append(sensor)

    @classmethod
    def make(cls, worlds, config, seed: int, indices):
        """The batch of ``worlds``, or :class:`gridnav.backend.Singles` where the engine cannot
        hold them (worlds that are not squares of one size, or inflated for a wide disc)."""
        shapes = {w.occupancy.shape for w in worlds}
        if len(shapes) != 1 or len(set(next(iter(shapes)))) != 1 or any(isinstance(w, InflatedWorld) for w in worlds):
            return Singles.make(worlds, config, seed, indices)
        return cls(worlds, config, seed, indices)

    def cell(self, k: int) -> tuple[int, int]:
        c = self._sim.cells[k]
        return int(c[0]), int(c[1])

    def position(self, k: int) -> tuple[float, float]:
        p = self._sim.pos[k]
        return float(p[0]), float(p[1])

    def read_sensors(self, ks) -> np.ndarray:
        return self._sim.readings(self._sensor_rngs, np.asarray(ks, dtype=np.int64))

    def step(self, ks, actions) -> list[Outcome]:
        bad = [a for a in actions if not 0 <= int(a) < 8]
        if bad:
            raise ConfigError("action", bad[0], "an integer in [0, 7]")
        n = self._sim.num_envs
        moving = np.zeros(n, dtype=np.bool_)
        moves = np.zeros(n, dtype=np.int64)
        ks = np.asarray(ks, dtype=np.int64)
        moving[ks] = True
        moves[ks] = np.asarray(actions, dtype=np.int64)
        status, periods = self._sim.move(moves, moving)
        return [Outcome(STATUSES[int(status[k])], self.cell(int(k)), sim_time=float(periods[k]) * self._dt)
                for k in ks]
