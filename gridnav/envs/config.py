"""The keyword arguments of the grid environments, validated once and shared by the scalar and
the vector environment (so both read the same world, observation and reward settings)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..directions import DIAGONAL_RULES, NAMES
from ..errors import ConfigError
from ..features import FEATURE_SETS, feature_columns
from ..maps import GridMap, load_map
from ..sensors import check_rays
from ..validate import MAX_SIZE, as_array, brief, check_choice, check_int, check_number
from ..world import GridWorld, WorldConfig

OBSERVATIONS = tuple(k for k, cols in FEATURE_SETS.items() if not any(c.startswith("map_") for c in cols)) + ("patch",)
"""Values of ``features``: a paper feature set (not ``egomap``, whose map columns a policy builds
from its history), or ``patch`` (egocentric occupancy + goal)."""


@dataclass(frozen=True)
class GridNavConfig:
    """Every setting of ``gridnav/GridNav-v0`` (the environment's keyword arguments)."""

    size: int = 20
    """Side of the square world, in cells."""
    obstacle_prob: float = 0.1
    """Probability that a cell holds a single-cell obstacle."""
    walls: int = 0
    """Straight walls per world."""
    min_distance: float = 8.0
    """Least start-goal distance, in cells (cell centres, Euclidean)."""
    diagonal: str = "free"
    """Diagonal rule of the moves and of the world's connectivity: free or no-corner-cut."""
    wall_min_len: int = 3
    """Shortest wall, in cells."""
    wall_max_len: int | None = None
    """Longest wall, in cells (None: min(10, size))."""
    features: str = "dist+dir"
    """Observation: a feature set of gridnav.features.FEATURE_SETS, or ``patch``."""
    patch_size: int = 7
    """Side of the ``patch`` observation's occupancy window, in cells (odd, >= 3)."""
    arrival_reward: float = 1.0
    """Reward on the step that reaches the goal."""
    collision_penalty: float = 1.0
    """Subtracted on a step whose move is blocked (a blocked or outside cell, a cut corner)."""
    step_cost: float = 0.01
    """Subtracted per world unit of the attempted move (1 orthogonal, sqrt(2) diagonal), so the
    undiscounted optimum is the expert's shortest path."""
    shaping_gamma: float | None = None
    """Potential-based shaping gamma * phi(s') - phi(s), phi = -shaping_scale * cost-to-go
    (phi = 0 at a terminal state); None: off. Set it to the learner's discount. With
    ``end_on_collision``, phi = 0 at a crash hands back the whole progress bonus earned before
    it (a crash d units from the goal pays +shaping_scale * d), so the return of every crash
    telescopes to the same value whatever the progress: no dense signal, only variance. PPO on
    dist+dir reached 0.07 validation success with it and 0.99 without (gridnav.rl's default)."""
    shaping_scale: float = 0.1
    """Potential per world unit of cost-to-go."""
    end_on_collision: bool = True
    """True: a collision ends the episode (the paper's rule); False: the agent stays and goes on."""
    max_steps: int | None = None
    """The env's own step limit, truncating the episode (None: 4 * size). Gymnasium's
    ``make(ID, max_episode_steps=n)`` adds a TimeLimit of its own on top, so an episode then
    ends at the smaller of the two; pass ``max_steps`` to go past 4 * size."""
    num_worlds: int = 0
    """0: a fresh world every episode; K > 0: episodes draw from a fixed set of K worlds (at most
    :func:`max_worlds`: 429,496 of 20 x 20 with 8 rays, their tables in 8 GiB)."""
    world_seed: int = 0
    """Seed of the environment's world stream (see gridnav.envs.worlds)."""
    rays: int = 8
    """Range sensors in a feature-set observation (gridnav.sensors.RAYS: 8, 16 or 32): the
    observation starts with that many readings (16 or 32: float readings, not counts)."""
    map: GridMap | str | Path | None = field(default=None, compare=False)
    """A map (a :class:`gridnav.maps.GridMap`, or a file :func:`gridnav.maps.load_map` reads,
    kept as the loaded GridMap) whose occupancy every episode plays: world k is a start and goal
    drawn on it by :func:`gridnav.maps.draw_world` from ``env_rng(world_seed, k)``, connected
    under ``diagonal`` and at least ``min_distance`` apart (a MapError at reset when no such
    pair turns up). ``size``, ``obstacle_prob`` and the wall fields are then unused; the
    observation bounds, the goal features and the default step limit take the map's longer
    side (:attr:`side`). None: random square worlds. Scalar environments only: the vector
    environments refuse it (:func:`check_num_envs`)."""

    @classmethod
    def from_kwargs(cls, kwargs: dict) -> "GridNavConfig":
        """The config of a grid environment's keyword arguments (ConfigError naming one it does
        not take, as the physics environments' :meth:`physics.envs.PhysicsNavConfig.from_kwargs`)."""
        for k, v in kwargs.items():
            if k not in grid_fields():
                raise ConfigError(k, brief(v), "a keyword argument of GridNavConfig: " + ", ".join(grid_fields()))
        return cls(**kwargs)

    def __post_init__(self):
        if self.map is not None:
            if isinstance(self.map, (str, Path)):
                object.__setattr__(self, "map", load_map(self.map))
            elif not isinstance(self.map, GridMap):
                raise ConfigError("map", type(self.map).__name__, "None, a gridnav.maps.GridMap or a map file's path")
        check_int("size", self.size, 2, MAX_SIZE)
        check_choice("diagonal", self.diagonal, DIAGONAL_RULES)
        check_choice("features", self.features, OBSERVATIONS)
        check_int("patch_size", self.patch_size, 3, 2 * self.size + 1)
        if self.patch_size % 2 == 0:
            raise ConfigError("patch_size", self.patch_size, "an odd integer >= 3")
        for name in ("arrival_reward", "collision_penalty", "step_cost", "shaping_scale"):
            check_number(name, getattr(self, name))
        if self.shaping_gamma is not None:
            check_number("shaping_gamma", self.shaping_gamma, 0.0, 1.0)
        if not isinstance(self.end_on_collision, (bool, np.bool_)):
            raise ConfigError("end_on_collision", brief(self.end_on_collision), "True or False")
        if self.max_steps is not None:
            check_int("max_steps", self.max_steps, 1)
        check_rays(self.rays)  # before max_worlds reads it
        check_int("num_worlds", self.num_worlds, 0, max_worlds(self.side, self.rays))
        check_int("world_seed", self.world_seed, 0)
        if self.map is None:
            self.world_config  # validates the world fields (ConfigError names the field)
        else:  # the world fields are unused; the least distance is bounded by the map's own diagonal
            check_number("min_distance", self.min_distance, 0.0, math.hypot(self.map.height - 1, self.map.width - 1))

    @property
    def world_config(self) -> WorldConfig:
        """The gridnav.world.WorldConfig the episode worlds are drawn with."""
        wmax = min(10, self.size) if self.wall_max_len is None else self.wall_max_len
        return WorldConfig(size=self.size, obstacle_prob=self.obstacle_prob, wall_count=self.walls,
                           wall_min_len=min(self.wall_min_len, wmax) if self.wall_max_len is None else self.wall_min_len,
                           wall_max_len=wmax, min_start_goal_distance=self.min_distance,
                           diagonal=self.diagonal)

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) of the episode worlds, cells: the map's, else (size, size)."""
        return (self.size, self.size) if self.map is None else (self.map.height, self.map.width)

    @property
    def side(self) -> int:
        """The worlds' longer side, cells (``size`` without a map)."""
        return max(self.shape)

    @property
    def step_limit(self) -> int:
        return 4 * self.side if self.max_steps is None else self.max_steps

    @property
    def obs_size(self) -> int:
        if self.features == "patch":
            return self.patch_size ** 2 + len(FEATURE_SETS["dist+dir-sincos"]) - 8
        return len(feature_columns(self.features, self.rays))

    def obs_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """float32 (low, high) of the observation vector."""
        far = (self.side - 1) * math.sqrt(2.0)
        if self.features == "patch":
            k2 = self.patch_size ** 2
            low = np.r_[np.zeros(k2), 0.0, -1.0, -1.0]
            high = np.r_[np.ones(k2), far, 1.0, 1.0]
        else:
            bounds = {"distance_to_goal": (0.0, far), "goal_direction": (0.0, 2 * math.pi),
                      "goal_direction_sin": (-1.0, 1.0), "goal_direction_cos": (-1.0, 1.0)}
            cols = feature_columns(self.features, self.rays)
            low = np.array([bounds.get(c, (0.0, self.side - 1))[0] for c in cols])
            high = np.array([bounds.get(c, (0.0, self.side - 1))[1] for c in cols])
        return low.astype(np.float32), high.astype(np.float32)


TABLE_BYTES = 2**33
"""Memory the stacked world tables of one environment (a pool of ``num_worlds`` worlds, or a
vector env's ``num_envs`` slots) may take: 8 GiB."""
MAX_ENVS = 2**16
"""The most envs a vector environment steps."""


def max_worlds(size: int, rays: int) -> int:
    """The most worlds of side ``size`` whose tables fit in :data:`TABLE_BYTES` (occupancy,
    cost-to-go, optimal moves and the sensors of every cell)."""
    per_cell = 1 + 8 + 1 + 8 + rays * (4 if rays == 8 else 8)
    return max(1, TABLE_BYTES // (size * size * per_cell))


def check_num_envs(num_envs, config: "GridNavConfig") -> int:
    """``num_envs`` of a vector environment: an integer in [1, MAX_ENVS] whose worlds' tables
    fit (:func:`max_worlds`). The vector environments (grid and physics) step compiled batches
    of generated square worlds, so a config with a ``map`` is refused here (ConfigError naming
    ``map``): make the scalar env on a map, or ``gymnasium.make_vec(..., vectorization_mode="sync")``."""
    if config.map is not None:
        raise ConfigError("map", str(config.map.path), "None in a vector environment (map= works in the scalar envs; "
                          "use gymnasium.make_vec(..., vectorization_mode='sync'))")
    return check_int("num_envs", num_envs, 1, min(MAX_ENVS, max_worlds(config.size, config.rays)))


def grid_fields() -> tuple[str, ...]:
    """The keyword arguments GridNavConfig takes (the grid part of every gridnav env's kwargs)."""
    from dataclasses import fields

    return tuple(f.name for f in fields(GridNavConfig))


def split_env_kwargs(kwargs: dict) -> tuple[dict, dict]:
    """(the GridNavConfig part, the rest) of an environment's keyword arguments: the physics
    environments take GridNavConfig's plus their own (see physics.envs.PhysicsNavConfig)."""
    names = set(grid_fields())
    return ({k: v for k, v in kwargs.items() if k in names}, {k: v for k, v in kwargs.items() if k not in names})


def with_time_limit(kwargs: dict, max_episode_steps: int | None) -> dict:
    """A vector env's keyword arguments with Gymnasium's ``max_episode_steps`` (which
    ``gymnasium.make_vec`` hands a vector entry point) folded into ``max_steps``: the episode
    ends at the smaller of the two, as a TimeLimit around each scalar env does in sync mode."""
    if max_episode_steps is None:
        return kwargs
    check_int("max_episode_steps", max_episode_steps, 1)
    own = GridNavConfig(**split_env_kwargs(kwargs)[0]).step_limit
    return {**kwargs, "max_steps": min(own, max_episode_steps)}


_MOVES = "an integer in [0, 7], one of the 8 moves (" + " ".join(NAMES) + ")"


def _integer_moves(actions, n: int, unused=None) -> np.ndarray | None:
    """``actions`` as (n,) int64 moves 0..7, or None when they are not (a float, a string, a
    bool or another count is refused, never rounded). Where ``unused`` is True (an env resetting
    this step) any integer is taken, and read as 0."""
    a = as_array(actions)
    if a.size != n or a.dtype.kind not in "iu":
        return None
    a = a.reshape(n).astype(np.int64, copy=False)
    if unused is not None and unused.any():
        a = np.where(unused, 0, a)
    return None if (a.view(np.uint64) > 7).any() else a  # a negative move is a huge unsigned one


def check_move(action) -> int:
    """``action`` as one of the 8 moves: an integer 0..7 (Python or numpy, or an integer array of
    one element)."""
    a = _integer_moves(action, 1)
    if a is None:
        raise ConfigError("action", brief(action), _MOVES)
    return int(a[0])


def check_moves(actions, n: int, unused: np.ndarray | None = None) -> np.ndarray:
    """``actions`` as (n,) int64 moves of a vector env, one integer 0..7 per env (any integer for
    an env where ``unused`` is True: one resetting this step, whose action is ignored)."""
    a = _integer_moves(actions, n, unused)
    if a is None:
        raise ConfigError("actions", brief(actions), f"{n} integers in [0, 7] (one per env)")
    return a


def check_render_mode(render_mode) -> str | None:
    """An environment's ``render_mode``: None or ``rgb_array`` (scalar and vector alike)."""
    if render_mode is not None and render_mode != "rgb_array":
        raise ConfigError("render_mode", brief(render_mode), "None or rgb_array")
    return render_mode


def check_reset_seed(seed) -> int | None:
    """A scalar env's ``reset(seed=)``: None (fresh entropy) or a non-negative integer (a numpy
    one too), as a Python int."""
    return None if seed is None else check_int("seed", seed, 0)


def check_reset_options(options, keys: tuple[str, ...] = ("world",)) -> dict:
    """``reset``'s ``options``: None or a dict of some of ``keys`` (a scalar env's: ``world``, a
    GridWorld; the physics envs add ``noise``), whose ``world`` (if given) is a GridWorld."""
    if options is None:
        return {}
    want = "None or a dict of " + ", ".join(map(repr, keys))
    if not isinstance(options, dict):
        raise ConfigError("options", type(options).__name__, want)
    for k in options:
        if k not in keys:
            raise ConfigError("options", f"a dict with key {brief(k)!r}", want)
    world = options.get("world")
    if world is not None and not isinstance(world, GridWorld):
        raise ConfigError("options['world']", type(world).__name__, "a GridWorld")
    return options


def reset_args(n: int, seed, options) -> tuple[list, np.ndarray]:
    """A vector env's ``reset(seed=, options=)`` as (per-env seeds, reset mask): None (fresh
    entropy), an int (env i seeded ``seed + i``) or a list of ``n`` ints or Nones (one each);
    ``options`` None or a dict whose ``reset_mask`` (an (n,) bool array, True: reset that env)
    picks the envs (a vector env takes no ``world``: make a scalar env to play a given world)."""
    if isinstance(seed, np.ndarray) and seed.ndim == 1:
        seed = seed.tolist()
    if seed is None or isinstance(seed, (list, tuple)):
        seeds = [None] * n if seed is None else [check_reset_seed(s) for s in seed]
        if len(seeds) != n:
            raise ConfigError("seed", f"a list of {len(seeds)} seeds", f"None, an integer or {n} seeds (one per env)")
    else:
        first = check_reset_seed(seed)
        seeds = [first + i for i in range(n)]
    mask = np.ones(n, dtype=np.bool_)
    if check_reset_options(options, ("reset_mask",)).get("reset_mask") is not None:
        mask = as_array(options["reset_mask"])
        if mask.dtype != np.bool_ or mask.shape != (n,):
            raise ConfigError("options['reset_mask']", brief(options["reset_mask"]), f"a bool array of shape ({n},)")
    return seeds, mask
