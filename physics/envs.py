"""The dynamic pymunk world as Gymnasium environments: ``gridnav/PhysicsNav-v0`` (the 8 moves,
each executed by :meth:`physics.PhysicsWorld.step`) and ``gridnav/PhysicsNavContinuous-v0`` (a
planar velocity command per control period, executed by :meth:`physics.PhysicsWorld.drive`).

``import gridnav`` registers both with string entry points (``physics.envs:...``), so nothing of
pymunk is imported until one is made. Their worlds, world stream, observation layout and reward
terms are those of ``gridnav/GridNav-v0`` (:mod:`gridnav.envs`), read from the same config
(:class:`gridnav.envs.config.GridNavConfig`) and the same world pool; the physics adds a
:class:`physics.PhysicsConfig` (keyword ``physics``: a PhysicsConfig or a dict of its fields)
and, for the continuous env, ``control_period``, ``goal_radius``, ``progress_scale`` and
``observe_velocity``.

Units: world units are cells, times simulated seconds, speeds cells per second.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gridnav.errors import ConfigError, ResetNeeded
from gridnav.envs.config import check_move, check_render_mode, check_reset_options, check_reset_seed
from gridnav.envs.grid_env import observe, step_reward
from gridnav.envs.render import top_down
from gridnav.envs.worlds import draw_world_index, env_pool, world_tables
from gridnav.features import feature_matrix
from gridnav.sensors import goal_features

from .envconfig import (CONTINUOUS_FIELDS, INFO_KEYS, NOISE_KEYS, PhysicsNavConfig, check_noise_option,  # noqa: F401
                        check_velocity, cost_to_go)
from .vector import PhysicsNavContinuousVectorEnv, PhysicsNavVectorEnv  # noqa: F401  (the entry points)
from .world import PhysicsWorld, noise_streams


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
    under evaluation seed ``seed`` uses). With ``map=`` (a path or a :class:`gridnav.maps.GridMap`)
    every world is that map, its start and goal drawn from the world index's stream (as
    GridNav-v0); the vector versions refuse ``map=``.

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
        self.render_mode = check_render_mode(render_mode)
        g = self.config.grid
        self.action_space = (spaces.Box(-1.0, 1.0, (2,), dtype=np.float32) if self.continuous
                             else spaces.Discrete(8))
        low, high = self.config.obs_bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._pool = env_pool(g)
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
        obs = feature_matrix(cols, g.features)[0].astype(np.float32)
        if self.config.observe_velocity:
            obs = np.r_[obs, self.config.velocity_columns(np.array([pw.velocity]))[0]]
        return obs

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
        super().reset(seed=check_reset_seed(seed))
        options = check_reset_options(options, ("world", "noise"))
        g = self.config.grid
        world = options.get("world")
        if world is None:
            self.world_index = draw_world_index(self.np_random, g.num_worlds)
            self._tables = self._pool.get(self.world_index)
        else:
            if world.occupancy.shape != g.shape:
                raise ConfigError("options['world']", world.occupancy.shape,
                                  f"a GridWorld of {g.shape[0]} rows x {g.shape[1]} columns (the env's)")
            self.world_index = -1
            self._tables = world_tables(world, g.diagonal, g.rays)
        key = int(self.np_random.integers(NOISE_KEYS))
        if "noise" in options:
            key, index = check_noise_option(options["noise"])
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
            a = check_velocity(action)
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
    the goal cell's centre (world units) and bearing to it (radians clockwise from north); with
    ``observe_velocity``, then the agent's velocity (vx, vy) / ``max_speed``, clipped to [-1, 1].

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
