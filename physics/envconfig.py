"""The settings of the physics environments (:class:`PhysicsNavConfig`) and what their scalar and
vector versions share: the info keys, the noise key range, the continuous env's cost-to-go."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gridnav.errors import ConfigError
from gridnav.envs.config import GridNavConfig, split_env_kwargs
from gridnav.validate import MAX_SEED, as_array, brief, check_bool, check_int, check_number

from .config import PhysicsConfig

CONTINUOUS_FIELDS = ("control_period", "goal_radius", "progress_scale", "observe_velocity")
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
    observe_velocity: bool = False
    """Continuous env: append the agent's velocity (vx, vy) / ``max_speed`` to the observation,
    each clipped to [-1, 1]. A command cannot reverse the velocity within one control period at
    the bounded acceleration, so without it the observation leaves out what the next command
    does (SAC on validation worlds: 0.440 success with it at 100k steps, 0.255 without)."""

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
                raise ConfigError("physics", brief(list(phys)), "fields of physics.PhysicsConfig") from e
        elif not isinstance(phys, PhysicsConfig):
            raise ConfigError("physics", type(phys).__name__, "a physics.PhysicsConfig, a dict of its fields or None")
        allowed = CONTINUOUS_FIELDS if continuous else ()
        for k in rest:
            if k not in allowed:
                raise ConfigError(k, brief(rest[k]), "a keyword argument of GridNavConfig, physics"
                                  + (", " + ", ".join(CONTINUOUS_FIELDS) if continuous else
                                     f" ({', '.join(CONTINUOUS_FIELDS)}: continuous env only)"))
        return cls(GridNavConfig(**grid_kw), phys, continuous, **rest)

    def __post_init__(self):
        if not self.physics.fits_a_cell:  # the envs run on raw grids: no inflated worlds
            raise ConfigError("physics.agent_radius", self.physics.agent_radius,
                              f"at most {0.5 - self.physics.settle_tolerance:g} cells (the envs' worlds are not inflated)")
        check_number("control_period", self.control_period, 0.0, 60.0, lo_open=True)
        check_number("goal_radius", self.goal_radius, 0.0, 1.0, lo_open=True)
        check_number("progress_scale", self.progress_scale, 0.0)
        check_bool("observe_velocity", self.observe_velocity)
        if self.observe_velocity and self.grid.features == "patch":
            raise ConfigError("observe_velocity", True, "False with the patch observation (a feature set's only)")

    def obs_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """float32 (low, high): GridNav-v0's, widened for readings off a cell centre (a physics
        reading is distance / step length - 0.5 >= -0.5, and < side) and for a continuous
        distance to the goal (< side * sqrt 2; side: the worlds' longer side, the map's on a map);
        with ``observe_velocity``, then [-1, 1] for each velocity column."""
        g = self.grid
        low, high = g.obs_bounds()
        n_sens = 0 if g.features == "patch" else g.rays
        low[:n_sens], high[:n_sens] = -0.5, g.side
        k = g.patch_size ** 2 if g.features == "patch" else g.rays
        high[k] = np.float32(g.side * math.sqrt(2.0))
        if self.observe_velocity:
            low, high = np.r_[low, -1.0, -1.0].astype(np.float32), np.r_[high, 1.0, 1.0].astype(np.float32)
        return low, high

    def velocity_columns(self, velocity: np.ndarray) -> np.ndarray:
        """The observation's velocity columns of (N, 2) agent velocities, cells per second:
        each divided by ``max_speed`` and clipped to [-1, 1], float32."""
        return np.clip(np.asarray(velocity, dtype=np.float64) / self.physics.max_speed, -1.0, 1.0).astype(np.float32)

    @property
    def step_cost(self) -> float:
        """Continuous env: cost of one command, ``step_cost`` per world unit the agent could
        cover at ``max_speed`` in a control period (so full speed costs what the grid's moves do)."""
        return self.grid.step_cost * self.physics.max_speed * self.control_period


def _velocities(actions, n: int, unused=None) -> np.ndarray | None:
    """``actions`` as (n, 2) float64 commands clipped to [-1, 1], or None when they are not n
    pairs of finite integers or floats (bools, strings and objects are refused, never converted);
    where ``unused`` is True (an env resetting this step) any number is taken, and read as 0."""
    a = as_array(actions)
    if a.size != 2 * n or a.dtype.kind not in "iuf":
        return None
    a = a.astype(np.float64).reshape(n, 2)
    if unused is not None and unused.any():
        a[unused] = 0.0
    return np.clip(a, -1.0, 1.0) if np.isfinite(a).all() else None


def check_velocity(action) -> np.ndarray:
    """The continuous env's ``action`` as a (2,) float64 command in [-1, 1] (clipped)."""
    a = _velocities(action, 1)
    if a is None:
        raise ConfigError("action", brief(action), "a finite (vx, vy) pair in [-1, 1] (times max_speed)")
    return a[0]


def check_velocities(actions, n: int, unused: np.ndarray | None = None) -> np.ndarray:
    """A continuous vector env's ``actions`` as (n, 2) float64 commands in [-1, 1] (clipped), one
    pair per env (any numbers for an env where ``unused`` is True: one resetting this step)."""
    a = _velocities(actions, n, unused)
    if a is None:
        raise ConfigError("actions", brief(actions),
                          f"{n} finite (vx, vy) pairs in [-1, 1] (times max_speed), one per env")
    return a


def check_noise_option(noise) -> tuple[int, int]:
    """A physics env's ``reset(options={"noise": (seed, index)})``: two non-negative integers,
    the evaluation seed (at most MAX_SEED) and the world index of ``noise_streams``."""
    if not isinstance(noise, (tuple, list)) or len(noise) != 2:
        raise ConfigError("options['noise']", brief(noise), "a (seed, index) pair of non-negative integers")
    return (check_int("options['noise'] seed", noise[0], 0, MAX_SEED),
            check_int("options['noise'] index", noise[1], 0))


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
