"""The vector versions of the physics environments: ``num_envs`` worlds stepped together
(:mod:`physics.batched`), the per-agent logic compiled (:mod:`physics.lockstep`). Their entry
points are ``physics.envs:PhysicsNavVectorEnv`` and ``physics.envs:PhysicsNavContinuousVectorEnv``."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from gridnav.directions import rule_code
from gridnav.errors import ResetNeeded
from gridnav.envs.config import check_moves, check_num_envs, check_render_mode, reset_args, with_time_limit
from gridnav.envs.render import top_down
from gridnav.envs.world_batch import WorldSlots
from gridnav.envs.worlds import draw_world_index, shared_pool
from gridnav.features import feature_matrix
from gridnav.sensors import goal_features

from .batched import BatchedSpace
from .envconfig import INFO_KEYS, NOISE_KEYS, PhysicsNavConfig, check_velocities
from .lockstep import COLLISION, costs_to_go, drive_outcome, move_rewards, optimal_actions, patches, py_hypots
from .world import noise_streams


class PhysicsNavVectorEnv(VectorEnv):
    """``num_envs`` physics environments stepped together (:class:`physics.batched.BatchedSpace`:
    each world in a persistent pymunk Space of its own, all of them stepped from compiled code,
    the bodies read and written through pymunk.batch's iterators in one buffer, one pair of
    contact callbacks, the controller, observations and rewards compiled). Sub-env i gives what
    a :class:`PhysicsNavEnv` (or the continuous one) seeded ``seed + i`` gives with the same
    actions: the same observations, rewards, ends, infos, positions and worlds, to the bit
    (tested against SyncVectorEnv; the contract is 1e-6). The 8 moves run in lockstep, an agent
    whose move has ended frozen until its next. Autoreset is Gymnasium 1.x ``NEXT_STEP`` (as
    GridNav-v0's vector env); ``reset(options={"reset_mask": m})`` resets only the envs where
    ``m`` is True.

    Worlds: with ``num_worlds=K`` each pool world has its Space, built when the env is made (up
    to max(4N, 1024) of them, ~150 KB each; with more worlds a Space is built on a world's first
    use, over the least recently used one no env plays), and a reset moves the agent there;
    with fresh worlds (``num_worlds=0``) each env has a Space, whose boxes a reset swaps for the
    new world's (the worlds of the envs resetting together drawn in one compiled batch). No
    Space is rebuilt.

    Attributes: ``worlds``, ``positions`` ((N, 2) agent centres), ``cells``, ``world_indices``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8, "autoreset_mode": AutoresetMode.NEXT_STEP}
    continuous = False

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, max_episode_steps: int | None = None,
                 **kwargs):
        self.config = cfg = PhysicsNavConfig.from_kwargs(with_time_limit(kwargs, max_episode_steps), self.continuous)
        self.num_envs = n = check_num_envs(num_envs, cfg.grid)
        self.render_mode = check_render_mode(render_mode)
        g = cfg.grid
        self.single_action_space = (spaces.Box(-1.0, 1.0, (2,), dtype=np.float32) if self.continuous
                                    else spaces.Discrete(8))
        low, high = cfg.obs_bounds()
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._pool = shared_pool(g.world_config, g.world_seed, g.num_worlds, g.rays)
        # pool worlds are read from the pool's slots (slot = world index), fresh worlds drawn in
        # compiled batches into slots of their own (slot = env)
        store = self._pool.slots if g.num_worlds else WorldSlots(g.world_config, g.world_seed, n, g.rays, tables=False)
        self._sim = BatchedSpace(cfg.physics, n, g.size, g.rays, store, discrete=not self.continuous,
                                 pooled=g.num_worlds > 0)
        if 0 < g.num_worlds <= self._sim.cached:  # every pool world's Space, built now
            self._pool.fill(np.arange(g.num_worlds))
            for k in range(g.num_worlds):
                self._sim.prebuild(k, self._pool.get(k).world.occupancy)
        self._rule = rule_code(g.diagonal)
        self._every = np.arange(n)
        self._noise = cfg.physics.sensor_noise_std > 0 or cfg.physics.actuation_noise
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._sensor_rngs: list[np.random.Generator | None] = [None] * n
        self.world_indices = np.zeros(n, dtype=np.int64)
        self._steps = np.zeros(n, dtype=np.int64)
        self._cost = np.zeros(n)  # the continuous env's cost-to-go at each agent's position ...
        self._cost_stale = np.ones(n, dtype=np.bool_)  # ... unless it was reset since
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._started = False
        self._obs = np.zeros((n,) + self.single_observation_space.shape, dtype=np.float32)
        self._rew = np.zeros(n)
        self._term = np.zeros(n, dtype=np.bool_)
        self._trunc = np.zeros(n, dtype=np.bool_)
        self._info = {k: np.zeros(n, dtype=d) for k, d in zip(INFO_KEYS, (np.bool_, np.bool_, np.int64, np.float64))}

    @property
    def worlds(self):
        return [self._sim.world(i) if self._rngs[i] is not None else None for i in range(self.num_envs)]

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) agent centres, world units."""
        return self._sim.positions

    @property
    def cells(self) -> np.ndarray:
        """(N, 2) agent cells (x, y)."""
        return self._sim.cells.copy()

    # -- internals -------------------------------------------------------------
    def _reset_envs(self, idx: np.ndarray, seeds) -> None:
        """Reset envs ``idx`` as PhysicsNavEnv.reset does: the world index then the noise key from
        each env's ``np_random`` (fresh entropy for an env never seeded; ``seeds[j]`` reseeds env
        ``idx[j]``), the world, the agent at rest on its start."""
        g, sim = self.config.grid, self._sim
        keys, noise = np.zeros(len(idx), dtype=np.int64), []
        for j, (i, seed) in enumerate(zip(idx, seeds)):
            if seed is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(seed)[0]
            keys[j] = draw_world_index(self._rngs[i], g.num_worlds)
            q = int(self._rngs[i].integers(NOISE_KEYS))
            noise.append(noise_streams(q, int(keys[j])) if self._noise else (None, None))
        if g.num_worlds:  # the pool's worlds, generated once (in one compiled batch)
            if not self._pool.filled[keys].all():
                self._pool.fill(keys)
            slots = keys
        else:
            sim.store.build(keys, idx)
            slots = idx
        for i, s, (sensor, actuation) in zip(idx, slots, noise):
            sim.start(int(i), int(s), self._pool.get(int(s)).world if g.num_worlds else None, actuation)
            self._sensor_rngs[i] = sensor
        self.world_indices[idx] = keys
        self._steps[idx] = 0
        self._cost_stale[idx] = True

    def _observe(self, idx: np.ndarray) -> None:
        """Observations and infos (but collision and sim_time) of envs ``idx``, as
        PhysicsNavEnv._observe and _info give them."""
        g, sim = self.config.grid, self._sim
        st, site = sim.store, sim.site[idx]
        readings = sim.readings(self._sensor_rngs, idx)
        cells, goal = sim.cells[idx], st.goal[site]
        if self.continuous:  # goal features from the continuous centre (cell coordinates - 0.5)
            pos = sim.pos[idx]
            dist, bear = goal_features(pos[:, 0] - 0.5, pos[:, 1] - 0.5, goal[:, 0], goal[:, 1])
            success = py_hypots(pos[:, 0] - goal[:, 0] - 0.5, pos[:, 1] - goal[:, 1] - 0.5) <= self.config.goal_radius
        else:
            dist, bear = goal_features(cells[:, 0], cells[:, 1], goal[:, 0], goal[:, 1])
            success = (cells == goal).all(axis=1)
        if g.features == "patch":
            obs = np.zeros((len(idx), self._obs.shape[1]), dtype=np.float32)
            patches(st.occ, site, cells, g.patch_size // 2, obs)
            cols = {f"sensor_{i}": np.zeros(len(idx)) for i in range(8)}
            cols.update(distance_to_goal=dist, goal_direction=bear)
            obs[:, -3:] = feature_matrix(cols, "dist+dir-sincos")[:, 8:]
        else:
            cols = {f"sensor_{i}": readings[:, i] for i in range(g.rays)}
            cols.update(distance_to_goal=dist, goal_direction=bear)
            obs = feature_matrix(cols, g.features).astype(np.float32)
            if self.config.observe_velocity:
                obs = np.c_[obs, self.config.velocity_columns(sim.vel[idx])]
        self._obs[idx] = obs
        optimal = np.zeros(len(idx), dtype=np.int64)
        optimal_actions(st.occ, st.dist_flat, st.reach, site, cells, self._rule, optimal)
        self._info["is_success"][idx] = success
        self._info["optimal_actions"][idx] = optimal

    def _infos(self) -> dict:
        out = {}
        for k in INFO_KEYS:
            out[k] = self._info[k].copy()
            out["_" + k] = np.ones(self.num_envs, dtype=np.bool_)
        return out

    def _actions(self, actions, moving: np.ndarray) -> np.ndarray:
        """The step's actions, checked as the scalar envs check theirs (a resetting env's is unused)."""
        check = check_velocities if self.continuous else check_moves
        return check(actions, self.num_envs, ~moving)

    def _move(self, acts: np.ndarray, moving: np.ndarray) -> None:
        """The 8 moves (PhysicsNavEnv.step): the controller in lockstep, the grid env's reward."""
        g, sim, dt = self.config.grid, self._sim, self.config.physics.dt
        cells0 = sim.cells.copy()
        status, periods = sim.move(acts, moving)
        collision = moving & (status == COLLISION)
        shaping = g.shaping_gamma is not None
        params = (g.step_cost, g.collision_penalty, g.arrival_reward, g.end_on_collision, shaping,
                  g.shaping_gamma if shaping else 0.0, g.shaping_scale)
        success = np.zeros(self.num_envs, dtype=np.bool_)
        st = sim.store
        move_rewards(moving, acts, collision, cells0, sim.cells, st.dist, st.goal, sim.site, params, self._steps,
                     g.step_limit, self._rew, success, self._term, self._trunc)
        self._info["collision"][:] = collision
        self._info["sim_time"][:] = np.where(moving, periods * dt, 0.0)

    def _drive(self, acts: np.ndarray, moving: np.ndarray) -> None:
        """Velocity commands (PhysicsNavContinuousEnv.step): all agents driven together."""
        cfg, sim = self.config, self._sim
        g, st = cfg.grid, sim.store
        stale = np.flatnonzero(self._cost_stale)  # the others' is the last command's d1
        if stale.size:
            fresh = np.zeros(stale.size)
            costs_to_go(st.dist, st.occ, sim.site[stale], sim.pos[stale], fresh)
            self._cost[stale] = fresh
        d0, d1 = self._cost.copy(), np.zeros(self.num_envs)
        touched = sim.drive(acts * cfg.physics.max_speed, moving, cfg.control_period) & moving
        costs_to_go(st.dist, st.occ, sim.site, sim.pos, d1)
        self._cost[:] = d1
        self._cost_stale[:] = False
        shaping = g.shaping_gamma is not None
        params = (cfg.goal_radius, cfg.step_cost, cfg.progress_scale, g.collision_penalty, g.arrival_reward,
                  g.end_on_collision, shaping, g.shaping_gamma if shaping else 0.0, g.shaping_scale)
        success = np.zeros(self.num_envs, dtype=np.bool_)
        drive_outcome(moving, touched, d0, d1, sim.pos, st.goal, sim.site, params, self._steps,
                      g.step_limit, self._rew, success, self._term, self._trunc)
        h = cfg.physics.substep_dt
        self._info["collision"][:] = touched
        self._info["sim_time"][:] = np.where(moving, max(1, round(cfg.control_period / h)) * h, 0.0)

    # -- API -------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        seeds, mask = reset_args(self.num_envs, seed, options)
        idx = np.flatnonzero(mask)
        self._reset_envs(idx, [seeds[i] for i in idx])
        self._observe(idx)
        self._info["collision"][idx] = False
        self._info["sim_time"][idx] = 0.0
        self._autoreset[mask] = False
        self._started = self._started or all(r is not None for r in self._rngs)  # every env reset once
        return self._obs.copy(), self._infos()

    def step(self, actions):
        if not self._started:
            raise ResetNeeded("step() before reset() of every env: call reset() first")
        resetting = self._autoreset
        moving = ~resetting
        acts = self._actions(actions, moving)
        if resetting.any():
            idx = np.flatnonzero(resetting)
            self._reset_envs(idx, [None] * len(idx))
        (self._drive if self.continuous else self._move)(acts, moving)
        self._observe(self._every)
        self._autoreset = self._term | self._trunc
        return self._obs.copy(), self._rew.copy(), self._term.copy(), self._trunc.copy(), self._infos()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        r, pos = self.config.physics.agent_radius, self.positions
        return tuple(None if w is None else top_down(w.occupancy, w.start, w.goal, tuple(c), position=tuple(p),
                                                    radius=r)
                     for w, c, p in zip(self.worlds, self._sim.cells, pos))

    def close_extras(self, **kwargs):
        self._sim = None


class PhysicsNavContinuousVectorEnv(PhysicsNavVectorEnv):
    """The vector version of ``gridnav/PhysicsNavContinuous-v0`` (see PhysicsNavVectorEnv)."""

    continuous = True
