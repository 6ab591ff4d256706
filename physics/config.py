"""PhysicsConfig: the agent, the controller and the sensors of a physics world.

World units are cells (a cell is the unit square); times are simulated seconds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from gridnav.errors import ConfigError


def _number(name, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(name, value, "a number")
    value = float(value)
    if math.isnan(value):
        raise ConfigError(name, value, "a number (not NaN)")
    return value


def _open(name, value, lo, hi=math.inf, lo_closed=False) -> None:
    v = _number(name, value)
    ok = (v >= lo if lo_closed else v > lo) and v < hi
    if not ok:
        left = "[" if lo_closed else "("
        right = f"{hi:g})" if hi < math.inf else "inf)"
        raise ConfigError(name, value, f"a number in {left}{lo:g}, {right}")


@dataclass(frozen=True)
class PhysicsConfig:
    """How the agent moves and senses in a :class:`physics.PhysicsWorld`.

    Validated on construction: a bad value raises :class:`gridnav.ConfigError` naming the field,
    the value and the allowed range.
    """

    agent_radius: float = 0.3
    """Radius of the circular agent, world units (cells); in (0, 0.5) so it fits in a cell with
    room to spare (at 0.5 it would touch every neighbour)."""
    dt: float = 0.1
    """Control period, simulated seconds: the controller sets the agent's velocity once per
    ``dt``; the space advances in ``substeps`` equal sub-steps of ``dt / substeps``."""
    substeps: int = 2
    """pymunk ``Space.step`` calls per control period (>= 1)."""
    max_speed: float = 3.0
    """Agent speed along a move, cells per simulated second. The travel per sub-step,
    ``max_speed * dt / substeps``, must not exceed ``agent_radius`` (the design's
    no-tunnelling margin; contact is found by a swept-circle query either way)."""
    step_timeout: float = 5.0
    """Simulated seconds one move may take before it ends as ``timeout`` (> 0). A diagonal move
    takes ``sqrt(2) / max_speed`` seconds (rounded up to whole sub-steps)."""
    slop: float = 1e-9
    """Largest overlap allowed between the agent and an obstacle, world units (>= 0). The
    controller stops at first contact, so the overlap is 0 up to rounding; the value is also
    the pymunk space's ``collision_slop``."""
    sensor_range: float | None = None
    """Longest distance a sensor ray measures, world units; None: unlimited (the world's edge
    stops every ray, as on the grid). A ray that hits nothing within range reads the range."""
    ray_radius: float = 0.0
    """Thickness of a sensor ray: the radius of the circle swept along it, world units, in
    [0, agent_radius). 0 is a line (the grid-comparable sensor)."""
    sensor_noise_std: float = 0.0
    """Standard deviation of zero-mean Gaussian noise added to each measured distance, world
    units (>= 0); the noisy distance is clipped to [0, range]. Needs an explicit
    ``numpy.random.Generator`` (``PhysicsWorld(..., rng=...)``) when > 0."""

    def __post_init__(self):
        _open("agent_radius", self.agent_radius, 0.0, 0.5)
        _open("dt", self.dt, 0.0)
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)):
            raise ConfigError("substeps", self.substeps, "an integer >= 1")
        if self.substeps < 1:
            raise ConfigError("substeps", self.substeps, "an integer >= 1")
        _open("max_speed", self.max_speed, 0.0)
        fastest = self.agent_radius * self.substeps / self.dt
        if self.max_speed > fastest * (1.0 + 1e-12):
            raise ConfigError("max_speed", self.max_speed,
                              f"<= agent_radius * substeps / dt = {fastest:g} cells/s "
                              "(travel per sub-step at most the agent radius)")
        _open("step_timeout", self.step_timeout, 0.0)
        _open("slop", self.slop, 0.0, lo_closed=True)
        if self.sensor_range is not None:
            _open("sensor_range", self.sensor_range, 0.0)
        _open("ray_radius", self.ray_radius, 0.0, self.agent_radius, lo_closed=True)
        _open("sensor_noise_std", self.sensor_noise_std, 0.0, lo_closed=True)

    @property
    def substep_dt(self) -> float:
        """Simulated seconds per pymunk step."""
        return self.dt / self.substeps

    @property
    def substep_travel(self) -> float:
        """Distance the agent covers per sub-step, world units."""
        return self.max_speed * self.dt / self.substeps

    @classmethod
    def fastest(cls, agent_radius: float = 0.3, dt: float = 0.1, substeps: int = 2, **kw) -> "PhysicsConfig":
        """A config at the largest allowed speed: travel per sub-step equals the agent radius."""
        r, step = _number("agent_radius", agent_radius), _number("dt", dt)
        speed = r * substeps / step if step > 0 and isinstance(substeps, (int, np.integer)) else 1.0
        return cls(agent_radius=agent_radius, dt=dt, substeps=substeps, max_speed=speed, **kw)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PhysicsConfig":
        return cls(**d)
