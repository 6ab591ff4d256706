"""PhysicsConfig: the agent's body, its controller, its sensors and their noise.

World units are cells (a cell is the unit square), masses are arbitrary mass units, times are
simulated seconds, angles radians.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from gridnav.errors import ConfigError
from gridnav.inflation import MAX_RADIUS
from gridnav.validate import MIN_DT, check_int, check_number


@dataclass(frozen=True)
class PhysicsConfig:
    """How the agent moves and senses in a :class:`physics.PhysicsWorld`.

    The agent is a dynamic pymunk body (a disc of ``agent_radius`` and ``mass``) pulled by a
    kinematic control body through a pivot joint and a gear joint whose forces are bounded by
    ``mass * max_accel``; pymunk's solver resolves its contacts with the static obstacles.
    Validated on construction: a bad value raises :class:`gridnav.ConfigError` naming the
    field, the value and the allowed range.
    """

    agent_radius: float = 0.3
    """Radius of the circular agent, world units (cells), in (0, 64]. On a raw grid it must fit
    in a cell with room to settle (:attr:`fits_a_cell`); a wider disc runs on a
    :class:`gridnav.inflation.InflatedWorld` inflated by at least this radius."""
    mass: float = 1.0
    """Mass of the agent's body (> 0); its moment is that of a uniform disc."""
    friction: float = 0.2
    """Coulomb friction coefficient between the agent and an obstacle (>= 0); the obstacles'
    own coefficient is 1, and pymunk multiplies the two."""
    elasticity: float = 0.0
    """Restitution of a contact between the agent and an obstacle, in [0, 1] (0: no bounce)."""
    max_speed: float = 3.0
    """Fastest commanded speed, cells per simulated second (> 0). The travel per pymunk step,
    ``max_speed * dt / substeps``, must not exceed ``slop``: pymunk finds a contact only once
    the shapes overlap, so one step's travel bounds the deepest overlap of an impact."""
    max_accel: float = 15.0
    """Largest acceleration the controller's joints can give the agent, cells/s^2 (> 0): the
    joints' ``max_force`` is ``mass * max_accel``."""
    dt: float = 0.04
    """Control period, simulated seconds: the controller sets the control body's velocity once
    per ``dt``; the space advances in ``substeps`` pymunk steps of ``dt / substeps``."""
    substeps: int = 4
    """pymunk ``Space.step`` calls per control period (>= 1)."""
    settle_tolerance: float = 0.02
    """A move arrives when the agent's centre is within this distance of the target cell
    centre, world units, in (0, 0.5) ..."""
    settle_speed: float = 0.1
    """... and its speed is below this, cells per simulated second (> 0)."""
    step_timeout: float = 5.0
    """Simulated seconds one move may take before it ends as ``timeout`` (> 0); the return to
    the cell left after a collision or a time-out has the same budget."""
    slop: float = 0.03
    """pymunk's ``collision_slop``: the overlap between the agent and an obstacle the solver
    leaves alone, world units (> 0). Overlap never exceeds it (see ``max_speed``)."""
    sensor_range: float | None = None
    """Longest distance a sensor ray measures, world units; None: unlimited (the world's edge
    stops every ray, as on the grid). A ray that hits nothing within range reads the range."""
    ray_radius: float = 0.0
    """Thickness of a sensor ray: the radius of the circle swept along it, world units, in
    [0, agent_radius). 0 is a line (the grid-comparable sensor)."""
    sensor_noise_std: float = 0.0
    """Standard deviation of zero-mean Gaussian noise added to each measured distance, world
    units (>= 0); the noisy distance is clipped to [0, range]. Drawn from the world's sensor
    stream (``PhysicsWorld(..., rng=...)``, required when > 0)."""
    speed_noise_std: float = 0.0
    """Actuation noise: each velocity command's speed is multiplied by ``1 + N(0, std)``
    (dimensionless, >= 0) and clipped to [0, max_speed]. Drawn from the world's actuation
    stream (``PhysicsWorld(..., actuation_rng=...)``, required when this or
    ``heading_noise_std`` is > 0)."""
    heading_noise_std: float = 0.0
    """Actuation noise: each velocity command is turned by ``N(0, std)`` radians (>= 0)."""

    def __post_init__(self):
        check_number("agent_radius", self.agent_radius, 0.0, MAX_RADIUS, lo_open=True)
        check_number("mass", self.mass, 0.0, lo_open=True)
        check_number("friction", self.friction, 0.0)
        check_number("elasticity", self.elasticity, 0.0, 1.0)
        check_number("max_accel", self.max_accel, 0.0, lo_open=True)
        check_number("dt", self.dt, MIN_DT, 10.0)
        check_int("substeps", self.substeps, 1, 1000)
        check_number("slop", self.slop, 0.0, self.agent_radius, lo_open=True, hi_open=True)
        check_number("max_speed", self.max_speed, 0.0, lo_open=True)
        fastest = self.slop * self.substeps / self.dt
        if self.max_speed > fastest * (1.0 + 1e-12):
            raise ConfigError("max_speed", self.max_speed,
                              f"<= slop * substeps / dt = {fastest:g} cells/s "
                              "(travel per pymunk step at most the collision slop)")
        check_number("settle_tolerance", self.settle_tolerance, 0.0, 0.5, lo_open=True, hi_open=True)
        check_number("settle_speed", self.settle_speed, 0.0, lo_open=True)
        check_number("step_timeout", self.step_timeout, 0.0, lo_open=True)
        if self.sensor_range is not None:
            check_number("sensor_range", self.sensor_range, 0.0, lo_open=True)
        check_number("ray_radius", self.ray_radius, 0.0, self.agent_radius, hi_open=True)
        check_number("sensor_noise_std", self.sensor_noise_std, 0.0)
        check_number("speed_noise_std", self.speed_noise_std, 0.0)
        check_number("heading_noise_std", self.heading_noise_std, 0.0)

    @property
    def fits_a_cell(self) -> bool:
        """Whether the disc moves through one-cell corridors on a raw grid: a radius of at most
        half a cell less the settle tolerance (0.48 cells by default)."""
        return self.agent_radius <= 0.5 - self.settle_tolerance

    @property
    def substep_dt(self) -> float:
        """Simulated seconds per pymunk step."""
        return self.dt / self.substeps

    @property
    def substep_travel(self) -> float:
        """Largest distance the agent covers per pymunk step, world units."""
        return self.max_speed * self.dt / self.substeps

    @property
    def max_force(self) -> float:
        """Bound on the control joints' force, mass * cells/s^2."""
        return self.mass * self.max_accel

    @property
    def actuation_noise(self) -> bool:
        """Whether velocity commands are perturbed."""
        return self.speed_noise_std > 0 or self.heading_noise_std > 0

    @classmethod
    def fastest(cls, slop: float = 0.03, dt: float = 0.04, substeps: int = 4, **kw) -> "PhysicsConfig":
        """A config at the largest allowed speed: travel per pymunk step equals the slop."""
        s = check_number("slop", slop, 0.0, lo_open=True)
        step = check_number("dt", dt, 0.0, lo_open=True)
        n = check_int("substeps", substeps, 1)
        return cls(slop=slop, dt=dt, substeps=substeps, max_speed=s * n / step, **kw)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PhysicsConfig":
        return cls(**d)
