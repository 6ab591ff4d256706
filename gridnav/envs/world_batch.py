"""Environment worlds in batches, in compiled code: world ``k`` of a world seed with its per-cell
tables, written into slots of stacked arrays.

The same world as :func:`gridnav.envs.worlds.env_world` and the same tables as
:func:`gridnav.envs.worlds.world_tables`, bit for bit (tested): the stream is the numba port of
``SeedSequence(world_seed, spawn_key=(ENV_STREAM, k))`` + PCG64 (:mod:`gridnav._rng`), the
attempts are those of :func:`gridnav.world.generate_world` (the layout and candidates of
:func:`gridnav.world.build_world`, the dataset kernel's), a candidate's connectivity read from
the cost-to-go of :func:`gridnav.expert.distance_kernel` instead of an A* search, and the
tables come from the expert's optimal-move rule and the grid ray caster.

A 20x20 world takes ~3 us and its distance field ~11 us (the heap Dijkstra of
:func:`gridnav.expert.distance_field` ~33 us); the vector environment then reads the sensors
and the optimal moves of the cells its agents stand on (the same functions, per step) instead
of tabulating every cell (~55 us more), which a pool (``tables=True``) still does.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._rng import entropy_words, fill_random, pcg64_keyed
from ..errors import WorldGenerationError
from ..expert import distance_kernel, mask_field
from ..sensors import ray_counts, ray_readings, ray_vectors
from ..streams import ENV_STREAM
from ..world import PAIR_CANDIDATES, WorldConfig, candidate, failure_message, kernel_args, layout

_ENV_STREAM = np.uint64(ENV_STREAM)


@njit(cache=True)
def _draw_world(root, k, size, prob, walls, wmin, wmax, min_dist, rule, max_attempts, block, occ, sg,
                dist, reach, stack, moves, cx, cy, fail):
    """World ``k`` into ``occ`` and ``sg = [sx, sy, gx, gy]``, its cost-to-go into ``dist`` and
    ``reach``: the attempts of ``generate_world(config, env_rng(seed, k))`` (``root =
    entropy_words(seed)``; :func:`gridnav.world.build_from_stream`'s loop over
    :func:`gridnav.world.layout` and :func:`gridnav.world.candidate`), with a candidate's
    connectivity read from its goal's cost-to-go field (reachable from the start under the
    rule, as the A* search finds it), which the env needs anyway: the same world, without the
    search (5.5 us of a world's 19). False when every attempt failed (``fail[1], fail[2]``:
    attempts failing the distance / connectivity constraint)."""
    st = pcg64_keyed(root, _ENV_STREAM, k)
    far = 0
    link = 0
    for _ in range(max_attempts):
        fill_random(st, block)
        j = layout(block, size, prob, walls, wmin, wmax, occ)
        far_only = True
        for _ in range(PAIR_CANDIDATES):
            ok = candidate(block, j, size, occ, min_dist, sg)
            j += 4
            if not ok:
                continue
            distance_kernel(occ, sg[2], sg[3], rule, dist, reach, stack, moves, cx, cy)
            if reach[sg[1] * size + sg[0]]:
                return True
            far_only = False
        if far_only:
            far += 1
        else:
            link += 1
    fail[1] = far
    fail[2] = link
    return False


@njit(cache=True, inline="always")
def read_rays(occ, xs, ys, vx, vy, out):
    """The grid sensors at cells (xs[k], ys[k]) into ``out[k]``: :func:`gridnav.sensors.ray_readings`
    with the ray vectors ``vx, vy`` (16 or 32 rays), :func:`gridnav.sensors.ray_counts` when they
    are empty (8 rays), as :func:`gridnav.sensors.grid_sensors` reads them."""
    if vx.shape[0]:
        ray_readings(occ, xs, ys, vx, vy, out)
    else:
        ray_counts(occ, xs, ys, out)


@njit(cache=True)
def _cell_tables(occ, rule, vx, vy, g, reach, moves, sens, xs, ys, readings):
    """``moves`` and ``sens`` of every cell of ``occ`` (cost-to-go ``g``, flat), as
    ``optimal_moves`` and ``grid_sensors`` at the free cells (0 elsewhere) compute them:
    ``vx, vy`` the ray vectors for 16 or 32 rays, empty for 8 (counts)."""
    h, w = occ.shape
    mask_field(occ, g, reach, rule, moves)
    n = 0
    for y in range(h):
        for x in range(w):
            if not occ[y, x]:
                xs[n] = x
                ys[n] = y
                n += 1
    read_rays(occ, xs[:n], ys[:n], vx, vy, readings[:n])
    sens[:] = 0
    for j in range(n):
        for r in range(sens.shape[2]):
            sens[ys[j], xs[j], r] = readings[j, r]


@njit(cache=True)
def _build_kernel(root, keys, slots, size, prob, walls, wmin, wmax, min_dist, rule, max_attempts,
                  tables, vx, vy, occ, dist, reach, moves, sens, start, goal, fail, block, sg,
                  stack, legal_moves, cx, cy, xs, ys, readings):
    """World ``keys[j]`` and its cost-to-go (``dist``, ``reach``: flat [slot, c]) into slot
    ``slots[j]`` for every j, with ``tables`` also ``moves`` and ``sens``; stops at the first
    world that cannot be generated (``fail[0] = j``)."""
    for j in range(keys.shape[0]):
        s = slots[j]
        if not _draw_world(root, keys[j], size, prob, walls, wmin, wmax, min_dist, rule, max_attempts,
                           block, occ[s], sg, dist[s], reach[s], stack, legal_moves, cx, cy, fail):
            fail[0] = j
            return
        start[s, 0] = sg[0]
        start[s, 1] = sg[1]
        goal[s, 0] = sg[2]
        goal[s, 1] = sg[3]
        if tables:
            _cell_tables(occ[s], rule, vx, vy, dist[s], reach[s], moves[s], sens[s], xs, ys, readings)


class WorldSlots:
    """``capacity`` slots of environment worlds of one (config, world seed, rays), stacked so
    compiled code reads them: ``occ`` bool [slot, y, x], ``dist`` float64 [slot, y, x] (the
    cost-to-go, inf where unreachable; ``dist_flat`` and ``reach`` the same cells as [slot, c],
    c = y*w + x), ``start`` and ``goal`` int64 [slot, (x, y)]; with ``tables`` also ``moves``
    uint8 [slot, y, x] and ``sensors`` [slot, y, x, rays] of every cell (int32 counts for 8
    rays, float64 readings for 16 or 32; 0 at blocked cells), as
    :class:`gridnav.envs.worlds.WorldTables` holds them. The arrays come from ``np.zeros``, so
    untouched slots cost no memory."""

    def __init__(self, config: WorldConfig, world_seed: int, capacity: int, rays: int = 8,
                 tables: bool = True):
        self.config = config
        self.world_seed = world_seed
        self.rays = rays
        self.tables = bool(tables)
        s, n = config.size, capacity
        self.occ = np.zeros((n, s, s), dtype=np.bool_)
        self.dist = np.zeros((n, s, s), dtype=np.float64)
        self.dist_flat = self.dist.reshape(n, s * s)
        self.reach = np.zeros((n, s * s), dtype=np.bool_)
        t = n if tables else 0
        self.moves = np.zeros((t, s, s), dtype=np.uint8)
        self.sensors = np.zeros((t, s, s, rays), dtype=np.int32 if rays == 8 else np.float64)
        self.start = np.zeros((n, 2), dtype=np.int64)
        self.goal = np.zeros((n, 2), dtype=np.int64)
        self._root = entropy_words(world_seed)
        self._args = kernel_args(config) + (config.max_attempts, self.tables, *ray_arrays(rays))
        c = s * s
        self._scratch = (np.empty(config.block_size), np.empty(4, dtype=np.int64),
                         np.empty((3, 8 * c + 1), dtype=np.int64),
                         np.empty(c, dtype=np.int64), np.tile(np.arange(s), s), np.repeat(np.arange(s), s),
                         np.empty(c, dtype=np.int64), np.empty(c, dtype=np.int64), np.empty((c, rays), dtype=self.sensors.dtype))

    def build(self, keys, slots) -> None:
        """Write world ``keys[j]`` (an environment world index) into slot ``slots[j]``;
        WorldGenerationError (as ``generate_world``'s) for a world that cannot be drawn (the
        slots before it are written)."""
        keys = np.ascontiguousarray(keys, dtype=np.int64)
        slots = np.ascontiguousarray(slots, dtype=np.int64)
        fail = np.full(3, -1, dtype=np.int64)
        _build_kernel(self._root, keys, slots, *self._args, self.occ, self.dist_flat, self.reach,
                      self.moves, self.sensors, self.start, self.goal, fail, *self._scratch)
        if fail[0] >= 0:
            raise WorldGenerationError(failure_message(self.config, int(fail[1]), int(fail[2])))


def ray_arrays(rays: int) -> tuple[np.ndarray, np.ndarray]:
    """(vx, vy), the step vectors of :func:`gridnav.sensors.ray_vectors` for 16 or 32 rays, as
    ``ray_readings`` takes them; empty for 8 rays (read with ``ray_counts``)."""
    v = ray_vectors(rays) if rays != 8 else np.empty((0, 2))
    return np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1])
