"""The native vector version of ``gridnav/GridNav-v0``: N grid worlds stepped in one compiled call.

Sub-environment i behaves exactly as a :class:`~gridnav.envs.grid_env.GridNavEnv` with the same
keyword arguments, seeded ``seed + i`` (Gymnasium's convention) and driven with the same actions:
same worlds, observations, rewards, terminations, truncations and infos (tested). Autoreset is
Gymnasium 1.x ``NEXT_STEP``: the step after a sub-environment terminates or truncates resets it
(a new world drawn from its ``np_random``) and returns the reset observation and info with
reward 0 and neither flag set; the action given for it on that step is ignored.

Cost: a step is a few numba calls over all N envs; a reset draws one world index per env in
Python. With ``num_worlds=0`` the resets of a step then generate their fresh worlds in one
compiled batch (:mod:`gridnav.envs.world_batch`: ~17 us a 20x20 world with its distance field,
the scalar env's worlds bit for bit), and each step reads the sensors and optimal moves of the
agents' cells with the grid ray caster and the optimal-move rule; ``num_worlds=K`` draws from a
fixed set of K worlds generated once per process (the pool of :mod:`gridnav.envs.worlds`, whose
per-cell tables it reads).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from ..directions import DX, DY, STEP_LENGTH, rule_code
from ..errors import ResetNeeded
from ..expert import legal, optimal_mask_at
from ..world import GridWorld
from .config import GridNavConfig, check_moves, check_num_envs, check_render_mode, reset_args, with_time_limit
from .render import top_down
from .reward import reward
from .world_batch import WorldSlots, ray_arrays, read_rays
from .worlds import PATCH_GOAL_FEATURES, draw_world_indices, goal_table, shared_pool

_DX = DX.copy()
_DY = DY.copy()
_LEN = STEP_LENGTH.copy()

INFO_KEYS = ("is_success", "collision", "optimal_actions")


@njit(cache=True)
def _step_kernel(actions, resetting, widx, occ, dist, goal, cell, steps, rule, end_on_collision,
                 step_limit, step_cost, collision_penalty, arrival_reward, shaping, gamma, scale,
                 rewards, terminated, truncated, collision):
    """Move every env not resetting this step: the reward of ``gridnav.envs.reward``, the move
    rule of ``gridnav.expert.legal`` (as gridnav.backend.GridBackend)."""
    n = actions.shape[0]
    for i in range(n):
        rewards[i] = 0.0
        terminated[i] = False
        truncated[i] = False
        collision[i] = False
        if resetting[i]:
            continue
        w = widx[i]
        a = actions[i]
        x = cell[i, 0]
        y = cell[i, 1]
        blocked = not legal(occ[w], x, y, a, rule)  # the one move rule (gridnav.expert.legal)
        nx = x
        ny = y
        if not blocked:
            nx = x + _DX[a]
            ny = y + _DY[a]
        cell[i, 0] = nx
        cell[i, 1] = ny
        success = nx == goal[w, 0] and ny == goal[w, 1]
        steps[i] += 1
        term = success or (blocked and end_on_collision)
        trunc = (not term) and steps[i] >= step_limit
        rewards[i] = reward(step_cost, _LEN[a], collision_penalty, blocked, arrival_reward, success,
                            shaping, gamma, scale, term, dist[w, y, x], dist[w, ny, nx])
        terminated[i] = term
        truncated[i] = trunc
        collision[i] = blocked


@njit(cache=True)
def _masks_kernel(widx, cell, occ, dist, reach, moves, tables, rule, optimal):
    """The optimal-move bitmask of each agent's cell: from the pool's ``moves`` table, or (fresh
    worlds) :func:`gridnav.expert.optimal_mask_at` on the world's cost-to-go."""
    for i in range(widx.shape[0]):
        w = widx[i]
        if tables:
            optimal[i] = moves[w, cell[i, 1], cell[i, 0]]
        else:
            optimal[i] = optimal_mask_at(occ[w], dist[w], reach[w], cell[i, 0], cell[i, 1], rule)


@njit(cache=True)
def _features_kernel(widx, cell, occ, sensors, tables, vx, vy, goal, gtab, readings, obs, success):
    """Feature-set observations: the sensors of each agent's cell (from the pool's table, or
    read there with the grid ray caster), then the goal columns of ``gtab``. (Separate loops:
    the fused loop ran at half the speed.)"""
    n = widx.shape[0]
    size = occ.shape[1]
    g = gtab.shape[2]
    nr = readings.shape[1]
    if tables:
        for i in range(n):
            for j in range(nr):
                obs[i, j] = np.float32(sensors[widx[i], cell[i, 1], cell[i, 0], j])
    else:
        for i in range(n):
            read_rays(occ[widx[i]], cell[i:i + 1, 0], cell[i:i + 1, 1], vx, vy, readings[i:i + 1])
        for i in range(n):
            for j in range(nr):
                obs[i, j] = np.float32(readings[i, j])
    for i in range(n):
        w = widx[i]
        x = cell[i, 0]
        y = cell[i, 1]
        oy = goal[w, 1] - y + size - 1
        ox = goal[w, 0] - x + size - 1
        for j in range(g):
            obs[i, nr + j] = np.float32(gtab[oy, ox, j])
        success[i] = x == goal[w, 0] and y == goal[w, 1]


@njit(cache=True, inline="always")
def patch_window(occ, x, y, half, out):
    """The ``patch`` observation's occupancy window around cell (x, y) of ``occ`` into
    ``out[:k*k]`` (k = 2 * half + 1; 1 = blocked or outside, rows south to north), as
    :func:`gridnav.envs.grid_env.observe` builds it."""
    h, w = occ.shape
    k = 2 * half + 1
    for r in range(k):
        yy = y + r - half
        for c in range(k):
            xx = x + c - half
            inside = 0 <= xx < w and 0 <= yy < h
            out[r * k + c] = 1.0 if (not inside or occ[yy, xx]) else 0.0


@njit(cache=True)
def _patch_kernel(widx, cell, occ, goal, gtab, half, obs, success):
    n = widx.shape[0]
    size = occ.shape[1]
    k = 2 * half + 1
    g = gtab.shape[2]
    for i in range(n):
        w = widx[i]
        x = cell[i, 0]
        y = cell[i, 1]
        patch_window(occ[w], x, y, half, obs[i])
        oy = goal[w, 1] - y + size - 1
        ox = goal[w, 0] - x + size - 1
        for j in range(g):
            obs[i, k * k + j] = np.float32(gtab[oy, ox, j])
        success[i] = x == goal[w, 0] and y == goal[w, 1]


class GridNavVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~gridnav.envs.grid_env.GridNavEnv` stepped together
    (same keyword arguments; see that class for actions, observations, rewards and ends).

    Attributes: ``cells`` ((N, 2) int64 agent cells), ``worlds`` (the N current GridWorlds),
    ``world_indices`` ((N,) world indices drawn at the last resets).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, max_episode_steps: int | None = None,
                 **kwargs):
        self.config = cfg = GridNavConfig.from_kwargs(with_time_limit(kwargs, max_episode_steps))
        self.num_envs = check_num_envs(num_envs, cfg)
        self.render_mode = check_render_mode(render_mode)
        self.single_action_space = spaces.Discrete(8)
        low, high = cfg.obs_bounds()
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        n = num_envs
        # Pooled worlds are read from the pool's slots (slot = world index, with tables); fresh
        # worlds are built into N slots of their own (slot = env, no per-cell tables).
        self._pool = shared_pool(cfg.world_config, cfg.world_seed, cfg.num_worlds, cfg.rays) if cfg.num_worlds else None
        self._store = self._pool.slots if self._pool is not None else WorldSlots(
            cfg.world_config, cfg.world_seed, n, cfg.rays, tables=False)
        self._rule = rule_code(cfg.diagonal)
        goal_set = PATCH_GOAL_FEATURES if cfg.features == "patch" else cfg.features
        self._gtab = np.ascontiguousarray(goal_table(cfg.size, goal_set))
        self._rays = ray_arrays(cfg.rays)
        self._readings = np.zeros((n, cfg.rays), dtype=np.int64 if cfg.rays == 8 else np.float64)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._worlds: list[GridWorld | None] = [None] * n
        self._live = np.zeros(n, dtype=np.bool_)
        self.world_indices = np.zeros(n, dtype=np.int64)
        # slot of each env: its own (fresh worlds), else its world's (0 until its first reset)
        self._widx = np.arange(n, dtype=np.int64) if self._pool is None else np.zeros(n, dtype=np.int64)
        self.cells = np.zeros((n, 2), dtype=np.int64)
        self._steps = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._started = False
        self._obs = np.zeros((n, cfg.obs_size), dtype=np.float32)
        self._rewards = np.zeros(n, dtype=np.float64)
        self._term = np.zeros(n, dtype=np.bool_)
        self._trunc = np.zeros(n, dtype=np.bool_)
        self._success = np.zeros(n, dtype=np.bool_)
        self._collision = np.zeros(n, dtype=np.bool_)
        self._optimal = np.zeros(n, dtype=np.int64)
        self._all = np.ones(n, dtype=np.bool_)

    @property
    def worlds(self):
        return [self._world(i) for i in range(self.num_envs)]

    # -- internals -----------------------------------------------------------
    def _world(self, i: int):
        """Env i's GridWorld (built from the slots on first access after its reset)."""
        if not self._live[i]:
            return None
        if self._pool is not None:
            return self._pool.get(int(self.world_indices[i])).world
        if self._worlds[i] is None:
            st = self._store
            self._worlds[i] = GridWorld(st.occ[i].copy(), (int(st.start[i, 0]), int(st.start[i, 1])),
                                        (int(st.goal[i, 0]), int(st.goal[i, 1])))
        return self._worlds[i]

    def _reset_envs(self, idx: np.ndarray) -> None:
        """Reset envs ``idx``: each draws its world index from its own ``np_random``, then the
        worlds are generated (fresh) or looked up (pool) in one batch."""
        rngs, nw = self._rngs, self.config.num_worlds
        envs = idx.tolist()
        for i in envs:
            if rngs[i] is None:
                rngs[i], _ = seeding.np_random(None)
        keys = draw_world_indices([rngs[i] for i in envs], nw)
        if self._pool is not None:
            self._pool.fill(keys)
            self._widx[idx] = keys
            self.cells[idx] = self._store.start[keys]
        else:
            self._store.build(keys, idx)
            self.cells[idx] = self._store.start[idx]
            for i in envs:
                self._worlds[i] = None
        self.world_indices[idx] = keys
        self._steps[idx] = 0
        self._live[idx] = True

    def _observe(self) -> None:
        st, cfg = self._store, self.config
        if cfg.features == "patch":
            _patch_kernel(self._widx, self.cells, st.occ, st.goal, self._gtab, cfg.patch_size // 2, self._obs,
                          self._success)
        else:
            _features_kernel(self._widx, self.cells, st.occ, st.sensors, st.tables, *self._rays, st.goal,
                             self._gtab, self._readings, self._obs, self._success)
        _masks_kernel(self._widx, self.cells, st.occ, st.dist_flat, st.reach, st.moves, st.tables, self._rule,
                      self._optimal)

    def _infos(self) -> dict:
        return {"is_success": self._success.copy(), "_is_success": self._all.copy(),
                "collision": self._collision.copy(), "_collision": self._all.copy(),
                "optimal_actions": self._optimal.copy(), "_optimal_actions": self._all.copy()}

    # -- API -----------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        seeds, mask = reset_args(self.num_envs, seed, options)
        idx = np.flatnonzero(mask)
        for i in idx:
            if seeds[i] is not None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        self._reset_envs(idx)
        self._autoreset[mask] = False
        self._collision[mask] = False
        self._started = bool(self._live.all())  # every env reset at least once
        self._observe()
        return self._obs.copy(), self._infos()

    def step(self, actions):
        if not self._started:
            raise ResetNeeded("step() before reset() of every env: call reset() first")
        resetting = self._autoreset
        acts = check_moves(actions, self.num_envs, resetting)  # a resetting env's action is unused
        idx = np.flatnonzero(resetting)
        if idx.size:
            self._reset_envs(idx)
        cfg, st = self.config, self._store
        shaping = cfg.shaping_gamma is not None
        _step_kernel(acts, resetting, self._widx, st.occ, st.dist, st.goal, self.cells, self._steps,
                     self._rule, cfg.end_on_collision, cfg.step_limit, cfg.step_cost,
                     cfg.collision_penalty, cfg.arrival_reward, shaping,
                     cfg.shaping_gamma if shaping else 0.0, cfg.shaping_scale,
                     self._rewards, self._term, self._trunc, self._collision)
        self._observe()
        self._autoreset = self._term | self._trunc
        return (self._obs.copy(), self._rewards.copy(), self._term.copy(), self._trunc.copy(),
                self._infos())

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return tuple(None if w is None else top_down(w.occupancy, w.start, w.goal, c)
                     for w, c in zip(self.worlds, self.cells))
