"""``gridnav/GridNav-v0``: the exact grid world as a Gymnasium environment."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..backend import GridBackend
from ..directions import STEP_LENGTH, rule_code
from ..errors import ConfigError, ResetNeeded
from ..legality import observation_legal_moves
from .config import GridNavConfig, check_move, check_render_mode, check_reset_options, check_reset_seed
from .render import top_down
from .reward import reward
from .worlds import PATCH_GOAL_FEATURES, WorldTables, draw_world_index, env_pool, goal_table, world_tables


def observe(cfg: GridNavConfig, tables: WorldTables, cell) -> np.ndarray:
    """The float32 observation of an agent on ``cell`` of ``tables.world`` (see GridNavEnv)."""
    x, y = int(cell[0]), int(cell[1])
    gx, gy = tables.world.goal
    s = cfg.side
    if cfg.features == "patch":
        h = cfg.patch_size // 2
        pad = np.pad(tables.world.occupancy, h, constant_values=True)
        patch = pad[y:y + 2 * h + 1, x:x + 2 * h + 1]
        goal = goal_table(s, PATCH_GOAL_FEATURES)[gy - y + s - 1, gx - x + s - 1]
        return np.concatenate([patch.ravel(), goal]).astype(np.float32)
    goal = goal_table(s, cfg.features)[gy - y + s - 1, gx - x + s - 1]
    return np.concatenate([tables.sensors[y, x], goal]).astype(np.float32)


def step_reward(cfg: GridNavConfig, action: int, collision: bool, success: bool, terminated: bool,
                d_before: float, d_after: float) -> float:
    """The reward of one step (see GridNavEnv; :func:`gridnav.envs.reward.reward`); ``d_*``
    are cost-to-go values in world units."""
    shaping = cfg.shaping_gamma is not None
    return reward(cfg.step_cost, float(STEP_LENGTH[action]), cfg.collision_penalty, bool(collision),
                  cfg.arrival_reward, bool(success), shaping, cfg.shaping_gamma if shaping else 0.0,
                  cfg.shaping_scale, bool(terminated), float(d_before), float(d_after))


class GridNavEnv(gym.Env):
    """Reach the goal of a random grid world with the 8 moves.

    ## Description
    Each episode draws a world of ``gridnav.world`` (single-cell obstacles, straight walls, a
    start and a goal at least ``min_distance`` apart and connected under ``diagonal``) from the
    environment's own stream (``gridnav.envs.worlds``: disjoint from evaluation worlds). The
    agent starts on the start cell; a move goes to the neighbouring cell when it is legal under
    the diagonal rule (``free``: the target cell is free and inside; ``no-corner-cut``: also both
    orthogonal neighbours it passes), else it is a collision and the agent stays.

    ## Action space
    ``Discrete(8)``, clockwise from north, one cell per step (x east, y north):

    | action | 0 | 1  | 2 | 3  | 4 | 5  | 6 | 7  |
    |--------|---|----|---|----|---|----|---|----|
    | move   | N | NE | E | SE | S | SW | W | NW |

    ## Observation space
    A float32 ``Box``. With ``features`` a feature set of ``gridnav.features.FEATURE_SETS``
    (``dist``, ``dist+dir``, ``dist+dir-sincos``): that feature vector, the ``rays`` grid sensors (8 by default: free
    cells before the first blocked one, in direction order; 16 or 32: the float readings of
    ``gridnav.sensors``, ray j at bearing j * 360/rays degrees) then distance_to_goal (cells) and the
    goal bearing (radians clockwise from north, or its sine and cosine), exactly as a dataset row.
    With ``features="patch"``: the ``patch_size`` x ``patch_size`` occupancy window centred on
    the agent, north-up (the grid agent has no heading), flattened row by row as
    ``patch[dy + h, dx + h]`` for offsets ``dx, dy`` in ``[-h, h]`` (1 = blocked or outside the
    world), then distance_to_goal, sin and cos of the goal bearing.

    ## Rewards
    Per step: ``-step_cost * length`` (length 1 orthogonal, sqrt(2) diagonal, world units),
    ``-collision_penalty`` when the move is blocked, ``+arrival_reward`` on reaching the goal,
    and with ``shaping_gamma`` set, ``shaping_gamma * phi(s') - phi(s)`` with
    ``phi = -shaping_scale * cost-to-go`` (the expert's distance field, world units) and
    ``phi = 0`` at a terminal state: potential-based shaping, which leaves the optimal policy
    unchanged (Ng, Harada and Russell 1999) when ``shaping_gamma`` is the learner's discount.

    ## Episode end
    Terminated on the goal, and on a collision with ``end_on_collision`` (the paper's rule;
    otherwise the agent stays and the episode goes on). Truncated after ``max_steps``
    (default 4 * size); ``gymnasium.make(ID, max_episode_steps=n)`` adds Gymnasium's TimeLimit
    on top (the episode ends at the smaller), and the vector envs take ``max_episode_steps`` the
    same way (see :func:`gridnav.envs.config.with_time_limit`).

    ## Info
    ``is_success`` (bool, on the goal), ``collision`` (bool, this step's move was blocked),
    ``optimal_actions`` (int bitmask, bit i = move i is optimal at the current cell; 0 at the
    goal): what an imitation learner needs.

    ## Seeding
    ``reset(seed=s)`` seeds ``self.np_random`` once; each reset draws the episode's world index
    from it, so the same seed gives the same worlds and, with the same actions, the same
    trajectories. ``num_worlds`` > 0 restricts the worlds to a fixed set (shared, cached).
    ``reset(options={"world": grid_world})`` plays a given world instead (``world_index`` -1).
    With ``map=`` (a path or a :class:`gridnav.maps.GridMap`) every world is that map, with a
    start and goal drawn on it from world ``world_index``'s stream (:class:`gridnav.envs.worlds.MapPool`).

    Attributes: ``world`` (the episode's GridWorld), ``cell`` ((x, y)), ``position`` (the
    agent's centre, world units), ``config`` (a GridNavConfig), ``world_index``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 8}

    @classmethod
    def check_kwargs(cls, kwargs: dict) -> None:
        """ConfigError for bad keyword arguments, without building a world."""
        GridNavConfig.from_kwargs(kwargs)

    def __init__(self, render_mode: str | None = None, **kwargs):
        self.config = GridNavConfig.from_kwargs(kwargs)
        self.render_mode = check_render_mode(render_mode)
        self.action_space = spaces.Discrete(8)
        low, high = self.config.obs_bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._pool = env_pool(self.config)
        self._tables: WorldTables | None = None
        self._backend: GridBackend | None = None
        self._steps = 0
        self.world_index = -1

    # -- state ---------------------------------------------------------------
    @property
    def world(self):
        return None if self._tables is None else self._tables.world

    @property
    def cell(self) -> tuple[int, int]:
        return self._backend.cell

    @property
    def position(self) -> tuple[float, float]:
        return self._backend.position

    def _info(self, collision: bool) -> dict:
        x, y = self._backend.cell
        return {"is_success": (x, y) == tuple(self._tables.world.goal), "collision": bool(collision),
                "optimal_actions": int(self._tables.moves[y, x])}

    # -- API -----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=check_reset_seed(seed))
        world = check_reset_options(options).get("world")
        if world is None:
            self.world_index = draw_world_index(self.np_random, self.config.num_worlds)
            self._tables = self._pool.get(self.world_index)
        else:
            if world.occupancy.shape != self.config.shape:
                h, w = self.config.shape
                raise ConfigError("options['world']", world.occupancy.shape,
                                  f"a GridWorld of {h} rows x {w} columns (the env's)")
            self.world_index = -1
            self._tables = world_tables(world, self.config.diagonal, self.config.rays)
        self._backend = GridBackend(self._tables.world, self.config.diagonal, self.config.rays)
        self._backend.reset(self._tables.world.start)
        self._steps = 0
        return observe(self.config, self._tables, self._backend.cell), self._info(False)

    def step(self, action):
        if self._backend is None:
            raise ResetNeeded("step() before reset(): call reset() first")
        a = check_move(action)
        cfg = self.config
        x, y = self._backend.cell
        out = self._backend.step(a)
        nx, ny = self._backend.cell
        collision = out.status == "collision"
        success = (nx, ny) == tuple(self._tables.world.goal)
        self._steps += 1
        terminated = success or (collision and cfg.end_on_collision)
        truncated = (not terminated) and self._steps >= cfg.step_limit
        reward = step_reward(cfg, a, collision, success, terminated,
                             float(self._tables.dist[y, x]), float(self._tables.dist[ny, nx]))
        obs = observe(cfg, self._tables, (nx, ny))
        return obs, reward, terminated, truncated, self._info(collision)

    def action_masks(self) -> np.ndarray:
        """(8,) bool: the moves the current cell's rays show legal under the env's diagonal rule
        (:func:`gridnav.legality.observation_legal_moves`, the one legality-from-readings rule);
        sb3-contrib's MaskablePPO reads it (invalid-action masking)."""
        if self._backend is None:
            raise ResetNeeded("action_masks() before reset(): call reset() first")
        x, y = self._backend.cell
        return observation_legal_moves(self._tables.sensors[y, x][None], self.config.rays,
                                       rule_code(self.config.diagonal))[0]

    def render(self):
        if self.render_mode != "rgb_array" or self._tables is None:
            return None
        w = self._tables.world
        return top_down(w.occupancy, w.start, w.goal, self._backend.cell)
