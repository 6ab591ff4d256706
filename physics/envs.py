"""The dynamic pymunk world as Gymnasium environments: ``gridnav/PhysicsNav-v0`` (the 8 moves,
each executed by :meth:`physics.PhysicsWorld.step`) and ``gridnav/PhysicsNavContinuous-v0`` (a
planar velocity command per control period, executed by :meth:`physics.PhysicsWorld.drive`).

``import gridnav`` registers both with string entry points (``physics.envs:...``), so nothing of
pymunk is imported until one is made. Their worlds, world stream, observation layout and reward
terms are those of ``gridnav/GridNav-v0`` (:mod:`gridnav.envs`), read from the same config
(:class:`gridnav.envs.config.GridNavConfig`) and the same world pool; the physics adds a
:class:`physics.PhysicsConfig` (keyword ``physics``: a PhysicsConfig or a dict of its fields)
and, for the continuous env, ``control_period``, ``goal_radius`` and ``progress_scale``.

Units: world units are cells, times simulated seconds, speeds cells per second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from gridnav.errors import ConfigError, ResetNeeded
from gridnav.envs.config import GridNavConfig, check_move, check_reset_options, split_env_kwargs, with_time_limit
from gridnav.envs.grid_env import observe, step_reward
from gridnav.envs.grid_vector import reset_args
from gridnav.envs.render import top_down
from gridnav.envs.worlds import draw_world_index, shared_pool, world_tables
from gridnav.features import FEATURE_SETS, feature_matrix
from gridnav.sensors import goal_features
from gridnav.validate import check_int, check_number

from .config import PhysicsConfig
from .world import PhysicsWorld, noise_streams

CONTINUOUS_FIELDS = ("control_period", "goal_radius", "progress_scale")
"""Keyword arguments only the continuous environment takes."""
NOISE_KEYS = 2 ** 62
"""Range of the per-episode noise key drawn from ``np_random`` (see PhysicsNavEnv, Seeding)."""
INFO_KEYS = ("is_success", "collision", "optimal_actions", "sim_time")


@dataclass(frozen=True)
class PhysicsNavConfig:
    """Every setting of a physics environment: the grid env's, the physics', the continuous
    env's own. Build it from keyword arguments with :meth:`from_kwargs`."""

    grid: GridNavConfig
    """World, observation, reward and episode settings (GridNav-v0's keyword arguments; the
    diagonal rule defaults to ``no-corner-cut`` here, the rule a circle can follow)."""
    physics: PhysicsConfig
    """The agent's body, controller, sensors and noise."""
    continuous: bool = False
    """True: the Box(2) velocity-command environment."""
    control_period: float = 0.2
    """Continuous env: simulated seconds one velocity command is held (whole pymunk steps)."""
    goal_radius: float = 0.5
    """Continuous env: the episode succeeds when the agent's centre is within this distance of
    the goal cell's centre, world units, in (0, 1]."""
    progress_scale: float = 1.0
    """Continuous env: reward per world unit by which the cost-to-go shrinks in a step (as
    PointGoal navigation's reward; at 0.1 the -1 of a crash outweighs all progress, and SAC
    learned to creep about: 0.000 success at 10k steps against 0.067 at 1.0)."""

    @classmethod
    def from_kwargs(cls, kwargs: dict, continuous: bool) -> "PhysicsNavConfig":
        grid_kw, rest = split_env_kwargs(dict(kwargs))
        grid_kw.setdefault("diagonal", "no-corner-cut")
        phys = rest.pop("physics", None)
        if phys is None:
            phys = PhysicsConfig()
        elif isinstance(phys, dict):
            try:
                phys = PhysicsConfig(**phys)
            except TypeError as e:
                raise ConfigError("physics", sorted(phys), "fields of physics.PhysicsConfig") from e
        elif not isinstance(phys, PhysicsConfig):
            raise ConfigError("physics", type(phys).__name__, "a physics.PhysicsConfig, a dict of its fields or None")
        allowed = CONTINUOUS_FIELDS if continuous else ()
        for k in rest:
            if k not in allowed:
                raise ConfigError(k, rest[k], "a keyword argument of GridNavConfig, physics"
                                  + (", " + ", ".join(CONTINUOUS_FIELDS) if continuous else
                                     f" ({', '.join(CONTINUOUS_FIELDS)}: continuous env only)"))
        return cls(GridNavConfig(**grid_kw), phys, continuous, **rest)

    def __post_init__(self):
        check_number("control_period", self.control_period, 0.0, 60.0, lo_open=True)
        check_number("goal_radius", self.goal_radius, 0.0, 1.0, lo_open=True)
        check_number("progress_scale", self.progress_scale, 0.0)

    def obs_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """float32 (low, high): GridNav-v0's, widened for readings off a cell centre (a physics
        reading is distance / step length - 0.5 >= -0.5, and < size) and for a continuous
        distance to the goal (< size * sqrt 2)."""
        g = self.grid
        low, high = g.obs_bounds()
        n_sens = 0 if g.features == "patch" else g.rays
        low[:n_sens], high[:n_sens] = -0.5, g.size
        k = g.patch_size ** 2 if g.features == "patch" else g.rays
        high[k] = np.float32(g.size * math.sqrt(2.0))
        return low, high

    @property
    def step_cost(self) -> float:
        """Continuous env: cost of one command, ``step_cost`` per world unit the agent could
        cover at ``max_speed`` in a control period (so full speed costs what the grid's moves do)."""
        return self.grid.step_cost * self.physics.max_speed * self.control_period


def cost_to_go(dist: np.ndarray, occupancy: np.ndarray, position) -> float:
    """Approximate geodesic cost from a continuous ``position`` to the goal, world units: the
    least ``dist[c] + |position - centre(c)|`` over the free cells c of the 3x3 block around the
    cell holding the position (``dist``: the expert's distance field). Exact (``dist``) at a
    cell centre; continuous except where the block changes."""
    h, w = occupancy.shape
    px, py = float(position[0]), float(position[1])
    cx, cy = min(max(int(math.floor(px)), 0), w - 1), min(max(int(math.floor(py)), 0), h - 1)
    best = math.inf
    for y in range(max(cy - 1, 0), min(cy + 2, h)):
        for x in range(max(cx - 1, 0), min(cx + 2, w)):
            d = dist[y, x]
            if not occupancy[y, x] and math.isfinite(d):
                best = min(best, d + math.hypot(px - x - 0.5, py - y - 0.5))
    return best


class PhysicsNavEnv(gym.Env):
    """Reach the goal of a random grid world with the 8 moves, driven through pymunk.

    ## Description
    The worlds of ``gridnav/GridNav-v0`` (same keyword arguments, same world stream, diagonal
    rule default ``no-corner-cut``), each as a :class:`physics.PhysicsWorld`: a dynamic disc of
    ``physics.agent_radius`` pulled by a force-bounded controller, boxes for the blocked cells.

    ## Action space
    ``Discrete(8)``, the moves N, NE, E, SE, S, SW, W, NW: :meth:`PhysicsWorld.step` drives the
    agent toward the neighbouring cell's centre until it settles (``arrived``), touches an
    obstacle (``collision``: it is driven back to the cell it left) or times out.

    ## Observation space
    GridNav-v0's layout: with a feature set, the 8 physics sensor readings at the agent's
    continuous centre (free cells, fractional off a centre) then the goal features of its cell,
    exactly the columns ``gridnav.evaluate`` gives a policy on the physics backend; with
    ``patch``, the occupancy window around its cell and the goal's distance, sin, cos.

    ## Rewards, episode end
    GridNav-v0's (``gridnav.envs.grid_env.step_reward``): ``-step_cost * length``,
    ``-collision_penalty`` on a collision, ``+arrival_reward`` on the goal, optional
    potential-based shaping on the distance field. Terminated on the goal cell, and on a
    collision with ``end_on_collision``; truncated after ``max_steps`` (4 * size).

    ## Info
    ``is_success``, ``collision``, ``optimal_actions`` (bitmask at the cell, under the env's
    diagonal rule), ``sim_time`` (simulated seconds of this step).

    ## Seeding
    ``reset(seed=s)`` seeds ``np_random``; each reset draws the world index from it (as
    GridNav-v0) and then a noise key ``q``: the episode's sensor and actuation noise streams are
    ``physics.noise_streams(q, world_index)``, so each episode has its own. ``options``:
    ``{"world": GridWorld}`` plays that world; ``{"noise": (seed, index)}`` uses
    ``noise_streams(seed, index)`` instead (what the evaluation backend of world ``index``
    under evaluation seed ``seed`` uses).

    Attributes: ``world``, ``position`` (continuous centre), ``cell``, ``physics_world``,
    ``config`` (PhysicsNavConfig), ``world_index``, ``trail`` (centres after each step),
    ``path_length`` (world units travelled), ``readings`` (the last sensor readings).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}
    continuous = False

    @classmethod
    def check_kwargs(cls, kwargs: dict) -> None:
        """ConfigError for bad keyword arguments, without building a world."""
        PhysicsNavConfig.from_kwargs(dict(kwargs), cls.continuous)

    def __init__(self, render_mode: str | None = None, **kwargs):
        self.config = PhysicsNavConfig.from_kwargs(kwargs, self.continuous)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError("render_mode", render_mode, "None or rgb_array")
        self.render_mode = render_mode
        g = self.config.grid
        self.action_space = (spaces.Box(-1.0, 1.0, (2,), dtype=np.float32) if self.continuous
                             else spaces.Discrete(8))
        low, high = self.config.obs_bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._pool = shared_pool(g.world_config, g.world_seed, g.num_worlds, g.rays)
        self._tables = None
        self.physics_world: PhysicsWorld | None = None
        self._steps = 0
        self.world_index = -1
        self.trail: list[tuple[float, float]] = []
        self.path_length = 0.0
        self.readings = np.zeros(g.rays)

    # -- state ---------------------------------------------------------------
    @property
    def world(self):
        return None if self._tables is None else self._tables.world

    @property
    def cell(self) -> tuple[int, int]:
        return self.physics_world.cell

    @property
    def position(self) -> tuple[float, float]:
        return self.physics_world.position

    def _observe(self) -> np.ndarray:
        g, pw = self.config.grid, self.physics_world
        self.readings = pw.read_sensors()[0]
        x, y = pw.cell
        gx, gy = self._tables.world.goal
        if self.continuous:  # goal features from the continuous centre (cell coordinates - 0.5)
            px, py = pw.position
            dist, bear = goal_features(px - 0.5, py - 0.5, gx, gy)
        else:
            dist, bear = goal_features(x, y, gx, gy)
        if g.features == "patch":
            obs = observe(g, self._tables, (x, y))
            cols = {f"sensor_{i}": [0.0] for i in range(8)}
            cols.update(distance_to_goal=[float(dist)], goal_direction=[float(bear)])
            obs[-3:] = feature_matrix(cols, "dist+dir-sincos")[0, 8:]
            return obs
        cols = {f"sensor_{i}": [float(self.readings[i])] for i in range(g.rays)}
        cols.update(distance_to_goal=[float(dist)], goal_direction=[float(bear)])
        return feature_matrix(cols, g.features)[0].astype(np.float32)

    def _success(self) -> bool:
        if self.continuous:
            px, py = self.physics_world.position
            gx, gy = self._tables.world.goal
            return math.hypot(px - gx - 0.5, py - gy - 0.5) <= self.config.goal_radius
        return tuple(self.physics_world.cell) == tuple(self._tables.world.goal)

    def _info(self, collision: bool, sim_time: float) -> dict:
        x, y = self.physics_world.cell
        return {"is_success": self._success(), "collision": bool(collision),
                "optimal_actions": int(self._tables.moves[y, x]), "sim_time": float(sim_time)}

    # -- API -----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = check_reset_options(options)
        g = self.config.grid
        world = options.get("world")
        if world is None:
            self.world_index = draw_world_index(self.np_random, g.num_worlds)
            self._tables = self._pool.get(self.world_index)
        else:
            if world.occupancy.shape != (g.size, g.size):
                raise ConfigError("options['world']", world.occupancy.shape,
                                  f"a {g.size}x{g.size} GridWorld (the env's size)")
            self.world_index = -1
            self._tables = world_tables(world, g.diagonal, g.rays)
        key = int(self.np_random.integers(NOISE_KEYS))
        if "noise" in options:
            key, index = (int(v) for v in options["noise"])
        else:
            index = max(self.world_index, 0)
        sensor_rng, actuation_rng = noise_streams(key, index)
        self.physics_world = PhysicsWorld(self._tables.world, self.config.physics, rng=sensor_rng,
                                          actuation_rng=actuation_rng, rays=g.rays)
        self._steps = 0
        self.trail = [self.physics_world.position]
        self.path_length = 0.0
        return self._observe(), self._info(False, 0.0)

    def step(self, action):
        if self.physics_world is None:
            raise ResetNeeded("step() before reset(): call reset() first")
        cfg, g, pw, t = self.config, self.config.grid, self.physics_world, self._tables
        if self.continuous:
            a = np.asarray(action, dtype=np.float64).reshape(-1)
            if a.shape != (2,) or not np.all(np.isfinite(a)):
                raise ConfigError("action", action, "a finite (vx, vy) pair in [-1, 1] (times max_speed)")
            a = np.clip(a, -1.0, 1.0)
            p0 = pw.position
            d0 = cost_to_go(t.dist, t.world.occupancy, p0)
            res = pw.drive(a * cfg.physics.max_speed, cfg.control_period)
            p1, sim = res.position, res.sim_time
            collision = len(res.contacts) > 0
            success = self._success()
            d1 = cost_to_go(t.dist, t.world.occupancy, p1)
            terminated = success or (collision and g.end_on_collision)
            reward = -cfg.step_cost + cfg.progress_scale * (d0 - d1)
            if collision:
                reward -= g.collision_penalty
            if success:
                reward += g.arrival_reward
            if g.shaping_gamma is not None:
                reward += g.shaping_gamma * (0.0 if terminated else -g.shaping_scale * d1) + g.shaping_scale * d0
        else:
            a = check_move(action)
            x, y = pw.cell
            out = pw.step(a)
            nx, ny = pw.cell
            collision, sim = out.status == "collision", out.sim_time
            success = self._success()
            terminated = success or (collision and g.end_on_collision)
            reward = step_reward(g, a, collision, success, terminated, float(t.dist[y, x]), float(t.dist[ny, nx]))
            p1 = pw.position
        self._steps += 1
        truncated = (not terminated) and self._steps >= g.step_limit
        last = self.trail[-1]
        self.path_length += math.hypot(p1[0] - last[0], p1[1] - last[1])
        self.trail.append(p1)
        return self._observe(), float(reward), bool(terminated), bool(truncated), self._info(collision, sim)

    def render(self):
        if self.render_mode != "rgb_array" or self._tables is None:
            return None
        w = self._tables.world
        return top_down(w.occupancy, w.start, w.goal, self.cell, position=self.position,
                        radius=self.config.physics.agent_radius)


class PhysicsNavContinuousEnv(PhysicsNavEnv):
    """Reach the goal of a random grid world with planar velocity commands, through pymunk.

    ## Action space
    ``Box(-1, 1, (2,))``: the commanded velocity (vx, vy) in units of ``physics.max_speed``
    (x east, y north), held for ``control_period`` seconds by :meth:`PhysicsWorld.drive` (its
    norm clipped to max_speed, actuation noise applied, the joints' bounded force accelerating
    the agent toward it; contacts resolved by pymunk's solver).

    ## Observation space
    As PhysicsNav-v0, but the goal features are taken from the continuous centre: distance to
    the goal cell's centre (world units) and bearing to it (radians clockwise from north).

    ## Rewards
    Per command: ``-step_cost * max_speed * control_period``; ``+progress_scale * (d - d')``
    with ``d`` the approximate geodesic cost-to-go (:func:`cost_to_go`) before and after;
    ``-collision_penalty`` when a contact with an obstacle or the edge began during the command;
    ``+arrival_reward`` on arrival (centre within ``goal_radius`` of the goal centre); and with
    ``shaping_gamma`` set, GridNav-v0's potential-based shaping on ``d``.

    ## Episode end
    Terminated on arrival, and on a collision with ``end_on_collision``; truncated after
    ``max_steps`` commands (4 * size). Info, seeding, attributes: as PhysicsNav-v0.
    """

    continuous = True


class PhysicsNavVectorEnv(VectorEnv):
    """``num_envs`` physics environments stepped in one call: a Python loop over their pymunk
    spaces (pymunk steps one space per call), the observations, rewards and infos batched in
    numpy. Sub-env i is a :class:`PhysicsNavEnv` (or the continuous one) seeded ``seed + i``,
    so it gives exactly what that scalar env gives with the same actions (tested). Autoreset is
    Gymnasium 1.x ``NEXT_STEP`` (as GridNav-v0's vector env); ``reset(options={"reset_mask":
    m})`` resets only the envs where ``m`` is True."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8, "autoreset_mode": AutoresetMode.NEXT_STEP}
    env_class = PhysicsNavEnv

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, max_episode_steps: int | None = None,
                 **kwargs):
        self.num_envs = check_int("num_envs", num_envs, 1)
        kwargs = with_time_limit(kwargs, max_episode_steps)
        self.envs = [self.env_class(render_mode=render_mode, **kwargs) for _ in range(num_envs)]
        self.render_mode = render_mode
        self.config = self.envs[0].config
        self.single_action_space = self.envs[0].action_space
        self.single_observation_space = self.envs[0].observation_space
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        n = num_envs
        self._obs = np.zeros((n,) + self.single_observation_space.shape, dtype=np.float32)
        self._rew = np.zeros(n)
        self._term = np.zeros(n, dtype=np.bool_)
        self._trunc = np.zeros(n, dtype=np.bool_)
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._started = False
        self._info = {k: np.zeros(n, dtype=d) for k, d in zip(INFO_KEYS, (np.bool_, np.bool_, np.int64, np.float64))}
        self._seeded = [False] * n

    @property
    def worlds(self):
        return [e.world for e in self.envs]

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) agent centres, world units."""
        return np.array([e.position for e in self.envs])

    def _put(self, i: int, obs, info) -> None:
        self._obs[i] = obs
        for k in INFO_KEYS:
            self._info[k][i] = info[k]

    def _infos(self) -> dict:
        out = {}
        for k in INFO_KEYS:
            out[k] = self._info[k].copy()
            out["_" + k] = np.ones(self.num_envs, dtype=np.bool_)
        return out

    def _reset_one(self, i: int, seed=None) -> None:
        if seed is None and not self._seeded[i]:  # an unseeded env: fresh entropy, as Gymnasium
            seed = int(seeding.np_random(None)[0].integers(2 ** 31))
        self._seeded[i] = True
        self._put(i, *self.envs[i].reset(seed=seed))

    def reset(self, *, seed=None, options=None):
        seeds, mask = reset_args(self.num_envs, seed, options)
        for i in np.flatnonzero(mask):
            self._reset_one(int(i), seeds[i])
        self._autoreset[mask] = False
        self._started = True
        return self._obs.copy(), self._infos()

    def step(self, actions):
        if not self._started:
            raise ResetNeeded("step() before reset(): call reset() first")
        acts = np.asarray(actions)
        for i, env in enumerate(self.envs):
            if self._autoreset[i]:
                self._reset_one(i)
                self._rew[i], self._term[i], self._trunc[i] = 0.0, False, False
                continue
            obs, r, te, tr, info = env.step(acts[i])
            self._put(i, obs, info)
            self._rew[i], self._term[i], self._trunc[i] = r, te, tr
        self._autoreset = self._term | self._trunc
        return self._obs.copy(), self._rew.copy(), self._term.copy(), self._trunc.copy(), self._infos()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return tuple(e.render() for e in self.envs)

    def close_extras(self, **kwargs):
        for e in self.envs:
            e.close()


class PhysicsNavContinuousVectorEnv(PhysicsNavVectorEnv):
    """The vector version of ``gridnav/PhysicsNavContinuous-v0`` (see PhysicsNavVectorEnv)."""

    env_class = PhysicsNavContinuousEnv
