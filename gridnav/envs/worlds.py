"""Episode worlds of the Gymnasium environments: their stream, a shared pool, per-world tables.

World ``k`` of world seed ``s`` is ``generate_world(config, env_rng(s, k))`` with
``env_rng(s, k) = Generator(PCG64(SeedSequence(s, spawn_key=(ENV_STREAM, k))))``. Evaluation
worlds use ``spawn_key=(EVAL_STREAM, i)`` and dataset runs one-element spawn keys, so no
environment world repeats an evaluation (or dataset) world's draws.

An environment draws ``k`` with its own ``np_random`` at every reset: uniformly in
``[0, 2**62)`` (a fresh world each episode, ``num_worlds=0``) or in ``[0, num_worlds)`` (a fixed
training set of worlds, as Procgen's ``num_levels``). The pool of a (config, world seed) pair is
shared by every environment of the process and filled lazily, so a world is generated once and
the scalar and vector environments read the very same tables. The pool and the vector
environment's fresh worlds are built in compiled batches (:mod:`gridnav.envs.world_batch`, the
same worlds and tables bit for bit); the scalar environment's fresh worlds go through
:func:`env_world` and :func:`world_tables` here.

On a map (``GridNavConfig.map``), world ``k`` is the map's occupancy with a start and goal drawn
by :func:`gridnav.maps.draw_world` from the same ``env_rng(s, k)`` (:class:`MapPool`; the
environment draws ``k`` as above), so the map's episodes are as reproducible as the random ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..streams import ENV_STREAM
from ..expert import distance_field, optimal_moves
from ..features import FEATURE_SETS, SENSORS, feature_matrix
from ..maps import GridMap, draw_world
from ..sensors import goal_features, grid_sensors
from ..world import GridWorld, WorldConfig, generate_world
from .world_batch import WorldSlots


FRESH_KEYS = 2 ** 62
"""World indices a ``num_worlds=0`` environment draws from (a collision is negligible)."""

PATCH_GOAL_FEATURES = "dist+dir-sincos"
"""The feature set whose goal columns (distance, sin and cos of the bearing) follow the patch."""


def env_rng(world_seed: int, k: int) -> np.random.Generator:
    """Generator of environment world ``k`` of ``world_seed`` (disjoint from evaluation's)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(world_seed, spawn_key=(ENV_STREAM, k))))


def env_world(config: WorldConfig, world_seed: int, k: int) -> GridWorld:
    """Environment world ``k`` of ``world_seed``."""
    return generate_world(config, env_rng(world_seed, k))


@dataclass(frozen=True, eq=False)
class WorldTables:
    """A world with what a step needs, per cell [y, x]: the cost-to-go (world units, under the
    environment's diagonal rule), the optimal-move bitmask and the grid sensor readings."""

    world: GridWorld
    dist: np.ndarray
    """float64 [y, x] optimal cost to the goal (inf at blocked cells)."""
    moves: np.ndarray
    """uint8 [y, x] bitmask of the optimal moves (0 at the goal and blocked cells)."""
    sensors: np.ndarray
    """[y, x, rays] grid sensor readings (0 at blocked cells): int32 counts for 8 rays, float64
    readings for 16 or 32."""


def sensor_table(occupancy: np.ndarray, rays: int = 8) -> np.ndarray:
    """[y, x, rays] grid sensor readings of every free cell of ``occupancy`` (0 at blocked
    cells): int32 counts for 8 rays, float64 readings for 16 or 32."""
    occ = np.asarray(occupancy, dtype=bool)
    ys, xs = np.nonzero(~occ)
    sens = np.zeros(occ.shape + (rays,), dtype=np.int32 if rays == 8 else np.float64)
    sens[ys, xs] = grid_sensors(occ, np.stack([xs, ys], axis=1), rays)
    return sens


def world_tables(world: GridWorld, diagonal: str, rays: int = 8, sensors: np.ndarray | None = None) -> WorldTables:
    """The per-cell tables of ``world`` (computed with the expert and the ``rays`` grid sensors;
    ``sensors``: its :func:`sensor_table`, when already at hand, as for every world of one map)."""
    occ = world.occupancy
    dist = distance_field(occ, world.goal, diagonal)
    moves = optimal_moves(occ, world.goal, diagonal, dist)
    sens = sensor_table(occ, rays) if sensors is None else sensors
    return WorldTables(world, dist, moves, sens)


class MapPool:
    """Worlds ``k`` on one map: its occupancy, a start and goal drawn by
    :func:`gridnav.maps.draw_world` from ``env_rng(world_seed, k)`` under ``diagonal``, at least
    ``min_distance`` apart. The sensor table is the map's, computed once; with ``num_worlds`` >
    0 the tables of the worlds played are kept (at most ``num_worlds`` of them)."""

    def __init__(self, gmap: GridMap, diagonal: str, min_distance: float, world_seed: int, num_worlds: int,
                 rays: int = 8):
        self.map, self.diagonal, self.min_distance = gmap, diagonal, float(min_distance)
        self.world_seed, self.capacity, self.rays = world_seed, num_worlds, rays
        self.sensors = sensor_table(gmap.occupancy, rays)
        self.sensors.setflags(write=False)
        self._worlds: dict[int, WorldTables] = {}

    def world(self, k: int) -> GridWorld:
        """World ``k`` (its start and goal drawn on the map)."""
        return draw_world(self.map, env_rng(self.world_seed, k), self.diagonal, self.min_distance)

    def get(self, k: int) -> WorldTables:
        """World ``k``'s tables."""
        t = self._worlds.get(k)
        if t is None:
            t = world_tables(self.world(k), self.diagonal, self.rays, self.sensors)
            if self.capacity > 0:
                self._worlds[k] = t
        return t


def env_pool(config) -> "WorldPool | MapPool":
    """The world source of an environment with ``config`` (a GridNavConfig): a :class:`MapPool`
    on its ``map``, else the process-wide :func:`shared_pool`."""
    if config.map is not None:
        return MapPool(config.map, config.diagonal, config.min_distance, config.world_seed, config.num_worlds,
                       config.rays)
    return shared_pool(config.world_config, config.world_seed, config.num_worlds, config.rays)


class WorldPool:
    """Lazily generated worlds ``k`` of one (config, world seed, rays), their tables stacked in
    ``slots`` (a :class:`~gridnav.envs.world_batch.WorldSlots`, slot = k) so a vector
    environment reads them from compiled code.

    ``capacity`` > 0 allocates that many slots (untouched slots cost no memory: the arrays come
    from ``np.zeros``), filled by :meth:`fill` in compiled batches; ``capacity`` = 0 is a
    fresh-world source with no cache, whose :meth:`get` builds each world in Python (the
    reference the compiled worlds are tested against).
    """

    def __init__(self, config: WorldConfig, world_seed: int, capacity: int, rays: int = 8):
        self.config = config
        self.world_seed = world_seed
        self.capacity = capacity
        self.rays = rays
        self.slots = WorldSlots(config, world_seed, max(capacity, 0), rays, tables=True)
        self.filled = np.zeros(max(capacity, 0), dtype=np.bool_)
        self._worlds: dict[int, WorldTables] = {}

    def fill(self, keys) -> None:
        """Generate the worlds of ``keys`` (indices below ``capacity``) not generated yet."""
        keys = np.asarray(keys, dtype=np.int64)
        missing = np.unique(keys[~self.filled[keys]])
        if missing.size:
            self.slots.build(missing, missing)
            self.filled[missing] = True

    def get(self, k: int) -> WorldTables:
        """World ``k``'s tables (generated on first use when the pool caches)."""
        if self.capacity == 0:
            return world_tables(env_world(self.config, self.world_seed, k), self.config.diagonal, self.rays)
        t = self._worlds.get(k)
        if t is None:
            self.fill([k])
            s = self.slots
            world = GridWorld(s.occ[k].copy(), (int(s.start[k, 0]), int(s.start[k, 1])),
                              (int(s.goal[k, 0]), int(s.goal[k, 1])))
            t = self._worlds[k] = WorldTables(world, s.dist[k], s.moves[k], s.sensors[k])
        return t


_POOLS: dict[tuple, WorldPool] = {}
_MAX_POOLS = 8


def shared_pool(config: WorldConfig, world_seed: int, num_worlds: int, rays: int = 8) -> WorldPool:
    """The process-wide pool of (config, world_seed, num_worlds, rays); the oldest of more than
    eight is dropped."""
    key = (config, world_seed, num_worlds, rays)
    pool = _POOLS.get(key)
    if pool is None:
        if len(_POOLS) >= _MAX_POOLS:
            _POOLS.pop(next(iter(_POOLS)))
        pool = _POOLS[key] = WorldPool(config, world_seed, num_worlds, rays)
    return pool


def draw_world_index(rng: np.random.Generator, num_worlds: int) -> int:
    """The world index a reset draws from the environment's ``np_random``."""
    return int(rng.integers(num_worlds if num_worlds > 0 else FRESH_KEYS))


_FRESH_SHIFT = 64 - (FRESH_KEYS.bit_length() - 1)


def draw_world_indices(rngs, num_worlds: int) -> np.ndarray:
    """(len(rngs),) int64: :func:`draw_world_index` of each generator, in turn. For fresh
    worlds a PCG64 generator's draw is read as its raw 64-bit word shifted right by 2, at a
    fifth of the cost: ``Generator.integers(2**62)`` draws one word and, Lemire's bounded
    method with a power-of-two range having nothing to reject, returns its top 62 bits (the
    same value and the same generator state after it; tested)."""
    if num_worlds > 0:
        return np.array([int(r.integers(num_worlds)) for r in rngs], dtype=np.int64)
    return np.array([r.bit_generator.random_raw() >> _FRESH_SHIFT if type(r.bit_generator) is np.random.PCG64
                     else int(r.integers(FRESH_KEYS)) for r in rngs], dtype=np.int64)


# ----------------------------------------------------------------------------- goal features

_GOAL_TABLES: dict[tuple, np.ndarray] = {}


def goal_table(size: int, features: str) -> np.ndarray:
    """float64 [dy + size - 1, dx + size - 1, G]: the goal columns of feature set ``features``
    (every column after the 8 sensors) for the goal offset (dx, dy) = goal - cell, in cells.

    Computed once per (size, features) with :func:`gridnav.features.feature_matrix`, so the
    environments' goal features are the datasets' to the last bit, whatever the batch size."""
    key = (size, features)
    table = _GOAL_TABLES.get(key)
    if table is None:
        names = FEATURE_SETS[features]
        assert names[:8] == SENSORS
        off = np.arange(-(size - 1), size)
        dy, dx = np.meshgrid(off, off, indexing="ij")
        cols = {s: np.zeros(dx.size) for s in SENSORS}
        cols["distance_to_goal"], cols["goal_direction"] = goal_features(0, 0, dx.ravel(), dy.ravel())
        table = feature_matrix(cols, features)[:, 8:].reshape(2 * size - 1, 2 * size - 1, -1)
        table.setflags(write=False)
        _GOAL_TABLES[key] = table
    return table
