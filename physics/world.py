"""PhysicsWorld: a grid world as a pymunk space with a dynamic circular agent.

It implements the rollout backend interface of :mod:`gridnav.backend` (``reset``, ``step``,
``cell``, ``position``, ``read_sensors``), so evaluation and recording take it in place of the
exact grid, and adds a continuous command, :meth:`PhysicsWorld.drive`.

World units are cells (x east, y north; cell (x, y) is [x, x+1) x [y, y+1)), times simulated
seconds. The static geometry is :mod:`physics.geometry`; the sensors :mod:`physics.sensors`.

The agent is a DYNAMIC body (a disc of ``agent_radius`` and ``mass``) pulled by a kinematic
control body through a ``PivotJoint`` and a ``GearJoint`` (pymunk's tank idiom), both with
``max_bias = 0`` and ``max_force = mass * max_accel``: the joints make the agent's velocity
follow the control body's with at most ``max_accel`` of acceleration, and pymunk's solver owns
every contact (the agent slides along a wall it brushes; ``friction`` and ``elasticity`` are the
contact's). Contacts are observed through ``space.on_collision`` (:mod:`physics.contacts`).
Every motion comes from ``space.step``: a step of ``dt / substeps`` moves the agent at most
``max_speed * dt / substeps <= slop``, so an impact overlaps an obstacle by at most the slop.

The controller (:meth:`PhysicsWorld.step`, one of the 8 moves): once per control period ``dt``
it commands a velocity toward the target cell centre, of speed
``min(max_speed, sqrt(max_accel * d), d / (2 dt))`` at distance ``d`` (a braking profile at half
the available deceleration, then a proportional approach), and runs ``substeps`` pymunk steps.
The move ends

- ``arrived`` when the centre is within ``settle_tolerance`` of the target and the speed below
  ``settle_speed`` (the agent is not snapped: the next move starts from where it settled);
- ``collision`` at the end of the first control period in which the agent touched a static
  shape (a new contact, or the solver pushing against one it already touched); the controller
  then drives it back to the centre of the cell it left;
- ``timeout`` when it has not settled after ``step_timeout`` simulated seconds; it is driven
  back too.

A return that does not settle within ``step_timeout`` either puts the agent on the centre
(``PhysicsOutcome.placed``); in a free cell pair this is not expected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymunk
from pymunk._chipmunk_cffi import ffi, lib

from gridnav.backend import Outcome
from gridnav.directions import DX, DY
from gridnav.errors import ConfigError
from gridnav.inflation import InflatedWorld
from gridnav.streams import NOISE_STREAM
from gridnav.validate import check_number
from gridnav.world import GridWorld

from .config import PhysicsConfig
from .contacts import Contact, ContactLog
from .geometry import AGENT_FILTER, AGENT_TYPE, add_static_geometry
from .sensors import RangeSensors, SensorRays

_DIRS = tuple((int(DX[i]), int(DY[i])) for i in range(8))


@dataclass(frozen=True)
class PhysicsOutcome(Outcome):
    """A :class:`gridnav.backend.Outcome` with what the dynamics did. ``contact`` and ``hit``
    are the first contact's point and shape; ``trajectory`` holds the agent's centre at every
    control period (the start first, ``dt`` apart, the return after a collision included), so
    ``sim_time == (len(trajectory) - 1) * dt``."""

    contacts: tuple[Contact, ...] = ()
    """Every contact begun (or pushed against) during the move and its return."""
    overshoot: float = 0.0
    """Largest distance past the target along the move's direction, world units (>= 0)."""
    settle_error: float = math.nan
    """Distance from the target centre when the move arrived, world units (NaN otherwise)."""
    placed: bool = False
    """The return to the cell left did not settle in time and the agent was put there."""


@dataclass(frozen=True)
class DriveResult:
    """What one :meth:`PhysicsWorld.drive` did."""

    position: tuple[float, float]
    """The agent's centre at the end, world units."""
    velocity: tuple[float, float]
    """The agent's velocity at the end, cells per second."""
    contacts: tuple[Contact, ...] = ()
    """Contacts begun during the command."""
    sim_time: float = 0.0
    """Simulated seconds it ran (whole pymunk steps)."""
    command: tuple[float, float] = (0.0, 0.0)
    """The velocity actually commanded (after clipping and actuation noise), cells per second."""
    touching: tuple[Contact, ...] = field(default=())
    """Contacts still open at the end."""




def noise_streams(seed: int, index: int) -> tuple[np.random.Generator, np.random.Generator]:
    """(sensor, actuation) generators of world ``index`` under evaluation seed ``seed``: the two
    children of ``SeedSequence(seed, spawn_key=(NOISE_STREAM, index))``, so each stream is its
    own, both change with the seed and the world, and neither shares draws with a world's stream
    (``gridnav.evaluate.eval_rng``) or a dataset run's."""
    s, a = np.random.SeedSequence(int(seed), spawn_key=(NOISE_STREAM, int(index))).spawn(2)
    return np.random.default_rng(s), np.random.default_rng(a)


def agent_bodies(config: PhysicsConfig) -> tuple[pymunk.Body, pymunk.Circle, pymunk.Body]:
    """(agent body, its circle, control body) of a world with ``config``, not in any space: the
    DYNAMIC disc of ``agent_radius`` and ``mass`` (filter, collision type, friction, elasticity
    set) and the KINEMATIC body that pulls it (:func:`control_joints`)."""
    r = config.agent_radius
    body = pymunk.Body(config.mass, pymunk.moment_for_circle(config.mass, 0.0, r))
    circle = pymunk.Circle(body, r)
    circle.filter = AGENT_FILTER
    circle.collision_type = AGENT_TYPE
    circle.friction = config.friction
    circle.elasticity = config.elasticity
    return body, circle, pymunk.Body(body_type=pymunk.Body.KINEMATIC)


def control_joints(control: pymunk.Body, body: pymunk.Body, config: PhysicsConfig):
    """(pivot, gear): the joints by which ``control`` pulls ``body``, force-bounded, new (no
    accumulated impulse), not in any space."""
    pivot = pymunk.PivotJoint(control, body, (0.0, 0.0), (0.0, 0.0))
    gear = pymunk.GearJoint(control, body, 0.0, 1.0)
    _limit_joints(pivot, gear, config)
    return pivot, gear


def renew_joints(pivot: pymunk.PivotJoint, gear: pymunk.GearJoint, config: PhysicsConfig) -> None:
    """Make the joints of :func:`control_joints`, not in any space, new again in place: chipmunk's
    own initialisers (``cpPivotJointInit``, ``cpGearJointInit``) over the same memory give the
    state a new pair has (no accumulated impulse), without allocating one."""
    a, b = pivot.a._body, pivot.b._body
    lib.cpPivotJointInit(ffi.cast("cpPivotJoint *", pivot._constraint), a, b, (0.0, 0.0), (0.0, 0.0))
    lib.cpGearJointInit(ffi.cast("cpGearJoint *", gear._constraint), a, b, 0.0, 1.0)
    _limit_joints(pivot, gear, config)


def _limit_joints(pivot: pymunk.PivotJoint, gear: pymunk.GearJoint, config: PhysicsConfig) -> None:
    """The joints' bounds, through the chipmunk setters pymunk's ``max_bias`` and ``max_force``
    call."""
    p, g = pivot._constraint, gear._constraint
    lib.cpConstraintSetMaxBias(p, 0.0)  # velocity matching only: no pull toward the control body's position
    lib.cpConstraintSetMaxForce(p, config.max_force)
    lib.cpConstraintSetMaxBias(g, 0.0)
    lib.cpConstraintSetMaxForce(g, config.max_force * config.agent_radius)  # a torque: keeps the disc from spinning up on contacts


MAX_DRIVE_STEPS = 200_000
"""The most pymunk steps one :meth:`PhysicsWorld.drive` runs (seconds / (dt / substeps); a few
seconds of CPU), so no command can run without bound."""

class PhysicsWorld:
    """A :class:`gridnav.GridWorld` as a pymunk space with a dynamic circular agent.

    ``world``: the grid world; ``config``: a :class:`PhysicsConfig` (None: defaults); ``rng``:
    the sensor noise stream (required when ``config.sensor_noise_std > 0``); ``actuation_rng``:
    the actuation noise stream (required when ``config.speed_noise_std`` or
    ``heading_noise_std > 0``). :func:`noise_streams` derives both from (seed, world index).
    ``rays``: the range sensors (8, 16 or 32, :mod:`physics.sensors`).

    Attributes: ``world``, ``config``, ``rng``, ``actuation_rng``, ``space`` (the pymunk Space),
    ``obstacles`` (the box shapes), ``boundary`` (the four edge segments: south, east, north,
    west), ``agent_body`` (DYNAMIC), ``agent_shape`` (the circle), ``control_body`` (KINEMATIC),
    ``joints`` (pivot, gear), ``contact_log`` (:class:`physics.contacts.ContactLog`), ``time``
    (simulated seconds since construction).
    """

    def __init__(self, world: GridWorld, config: PhysicsConfig | None = None,
                 rng: np.random.Generator | None = None, actuation_rng: np.random.Generator | None = None,
                 rays: int = 8):
        if not isinstance(world, GridWorld):
            raise ConfigError("world", type(world).__name__, "a gridnav.GridWorld")
        config = PhysicsConfig() if config is None else config
        if not isinstance(config, PhysicsConfig):
            raise ConfigError("config", type(config).__name__, "a physics.PhysicsConfig or None")
        for name, g in (("rng", rng), ("actuation_rng", actuation_rng)):
            if g is not None and not isinstance(g, np.random.Generator):
                raise ConfigError(name, type(g).__name__, "a numpy.random.Generator or None")
        if config.sensor_noise_std > 0 and rng is None:
            raise ConfigError("rng", None, "a numpy.random.Generator when sensor_noise_std > 0")
        if config.actuation_noise and actuation_rng is None:
            raise ConfigError("actuation_rng", None,
                              "a numpy.random.Generator when speed_noise_std or heading_noise_std > 0")
        self.world, self.config, self.rng, self.actuation_rng = world, config, rng, actuation_rng
        occ = np.ascontiguousarray(world.obstacles if isinstance(world, InflatedWorld) else world.occupancy,
                                   dtype=bool)  # what the disc meets and its sensors measure
        if not config.fits_a_cell and not (isinstance(world, InflatedWorld) and world.radius >= config.agent_radius):
            raise ConfigError("agent_radius", config.agent_radius,
                              f"at most {0.5 - config.settle_tolerance:g} cells on a raw grid (half a cell less the "
                              "settle tolerance); a wider disc needs a gridnav.inflation.InflatedWorld inflated by "
                              "at least its radius")
        self._occ = world.occupancy  # where the centre may stand
        self.height, self.width = occ.shape

        space = pymunk.Space()
        space.collision_slop = config.slop
        self.rectangles, self.obstacles, self.boundary, self._box = add_static_geometry(space, occ)
        body, circle, control = agent_bodies(config)
        pivot, gear = control_joints(control, body, config)
        space.add(body, circle, control, pivot, gear)
        self.space, self.agent_body, self.agent_shape, self.control_body = space, body, circle, control
        self.joints = (pivot, gear)
        self.time = 0.0
        self.contact_log = ContactLog(space, lambda: self.time)
        self.sensors = RangeSensors(space, self._box, occ, config, body, rng, rays)

        self._h = config.substep_dt
        self._periods = max(1, math.floor(config.step_timeout / config.dt + 1e-9))
        self._brake = config.max_accel  # sqrt(2 * (max_accel / 2) * d)
        self._gain = 1.0 / (2.0 * config.dt)
        self._cell = (0, 0)
        self.reset(world.start)

    # ------------------------------------------------------------------ state

    @property
    def cell(self) -> tuple[int, int]:
        """The agent's cell (x, y): the last cell a move arrived on (after :meth:`drive`: the
        cell holding the agent's centre)."""
        return self._cell

    @property
    def position(self) -> tuple[float, float]:
        """The agent's centre, world units."""
        p = self.agent_body.position
        return float(p.x), float(p.y)

    @property
    def velocity(self) -> tuple[float, float]:
        """The agent's velocity, cells per second."""
        v = self.agent_body.velocity
        return float(v.x), float(v.y)

    def shape_box(self, shape) -> tuple[float, float, float, float] | None:
        """(x0, y0, x1, y1) of an obstacle shape, world units; for an edge segment, the region
        beyond the edge (infinite sides); None for a shape that is not this world's."""
        return self._box.get(shape)

    def reset(self, cell=None) -> None:
        """Put the agent at rest on the centre of ``cell`` (default: the world's start) and
        forget the contact record."""
        cell = self.world.start if cell is None else cell
        try:
            x, y = (int(v) for v in cell)
            ok = all(float(v) == int(v) for v in cell)
        except (TypeError, ValueError):
            ok = False
        if not ok or not (0 <= x < self.width and 0 <= y < self.height) or self._occ[y, x]:
            raise ConfigError("cell", cell, f"a free (x, y) cell inside the {self.width}x{self.height} grid")
        self._cell = (x, y)
        self._place(x, y)
        self.contact_log.clear()

    def _place(self, x: int, y: int) -> None:
        for b in (self.agent_body, self.control_body):
            b.position = (x + 0.5, y + 0.5)
            b.velocity = (0.0, 0.0)
            b.angular_velocity = 0.0
            b.angle = 0.0
        self.space.reindex_shapes_for_body(self.agent_body)

    # ------------------------------------------------------------------ commands

    def _command(self, vx: float, vy: float) -> tuple[float, float]:
        """Set the control body's velocity: actuation noise, then the speed clipped to max_speed."""
        cfg = self.config
        if self.actuation_rng is not None and cfg.actuation_noise:
            ds, dh = self.actuation_rng.normal(0.0, 1.0, 2)
            c, s = math.cos(dh * cfg.heading_noise_std), math.sin(dh * cfg.heading_noise_std)
            k = max(0.0, 1.0 + ds * cfg.speed_noise_std)
            vx, vy = k * (c * vx - s * vy), k * (s * vx + c * vy)
        speed = math.hypot(vx, vy)
        if speed > cfg.max_speed:
            vx, vy = vx * cfg.max_speed / speed, vy * cfg.max_speed / speed
        self.control_body.velocity = (vx, vy)
        return vx, vy

    def _goto(self, tx: float, ty: float, stop_on_contact: bool, traj: list) -> str:
        """Drive toward (tx, ty) for at most ``step_timeout``; append the centre after each control
        period to ``traj``. Returns arrived, collision (only with ``stop_on_contact``) or timeout."""
        cfg = self.config
        body, step, h, n = self.agent_body, self.space.step, self._h, cfg.substeps
        tol, vtol, vmax = cfg.settle_tolerance, cfg.settle_speed, cfg.max_speed
        brake, gain, log = self._brake, self._gain, self.contact_log
        begins, pushes = log.begins, log.pushes
        for _ in range(self._periods):
            p = body.position
            ex, ey = tx - p.x, ty - p.y
            d = math.hypot(ex, ey)
            if d <= tol and body.velocity.length <= vtol:
                self.control_body.velocity = (0.0, 0.0)
                return "arrived"
            s = min(vmax, math.sqrt(brake * d), gain * d) / d if d > 0.0 else 0.0
            self._command(ex * s, ey * s)
            for _ in range(n):
                step(h)
            self.time += cfg.dt
            p = body.position
            traj.append((p.x, p.y))
            if stop_on_contact and (log.begins != begins or log.pushes != pushes):
                self.control_body.velocity = (0.0, 0.0)
                return "collision"
        self.control_body.velocity = (0.0, 0.0)
        return "timeout"

    def step(self, action: int) -> PhysicsOutcome:
        """Drive the agent from its cell toward the centre of the neighbour in direction
        ``action`` (see the module docstring for the controller and the three endings)."""
        if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < 8:
            raise ConfigError("action", action, "an integer in [0, 7]")
        x, y = self._cell
        dx, dy = _DIRS[int(action)]
        tx, ty = x + dx + 0.5, y + dy + 0.5
        log = self.contact_log
        k0 = len(log.contacts)
        p = self.agent_body.position
        traj = [(p.x, p.y)]
        status = self._goto(tx, ty, True, traj)
        n_out = len(traj)
        placed = False
        if status == "arrived":
            self._cell = (x + dx, y + dy)
        else:
            if self._goto(x + 0.5, y + 0.5, False, traj) != "arrived":
                self._place(x, y)
                placed = True
                traj.append((x + 0.5, y + 0.5))
        trajectory = np.array(traj)
        out = trajectory[:n_out]
        norm = math.hypot(dx, dy)
        along = ((out[:, 0] - tx) * dx + (out[:, 1] - ty) * dy) / norm
        overshoot = max(0.0, float(along.max()))
        contacts = tuple(log.contacts[k0:])
        if status == "collision" and not contacts:  # pushing on a contact begun before this move
            contacts = log.touching
        first = contacts[0] if contacts and status == "collision" else None
        settle = math.hypot(out[-1, 0] - tx, out[-1, 1] - ty) if status == "arrived" else math.nan
        return PhysicsOutcome(status, self._cell, None if first is None else first.point,
                              None if first is None else first.shape, (len(traj) - 1) * self.config.dt,
                              trajectory, contacts, overshoot, settle, placed)

    def drive(self, velocity, seconds: float) -> DriveResult:
        """Command the planar ``velocity`` (vx, vy), cells per second (clipped to ``max_speed``,
        perturbed by the actuation noise), for ``seconds`` of simulated time (rounded to whole
        pymunk steps, at least one and at most :data:`MAX_DRIVE_STEPS`);
        the joints' bounded force accelerates the agent toward it.
        Afterwards ``cell`` is the cell holding the agent's centre."""
        try:
            vx, vy = (float(v) for v in velocity)
            ok = math.isfinite(vx) and math.isfinite(vy)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ConfigError("velocity", velocity, "a finite (vx, vy) pair, cells per second")
        seconds = check_number("seconds", seconds, 0.0, lo_open=True)
        n = max(1, round(seconds / self._h))
        if n > MAX_DRIVE_STEPS:
            raise ConfigError("seconds", seconds, f"at most {MAX_DRIVE_STEPS} pymunk steps of {self._h:g} s")
        log = self.contact_log
        k0 = len(log.contacts)
        cmd = self._command(vx, vy)
        step, h = self.space.step, self._h
        for _ in range(n):
            step(h)
        self.time += n * h
        p = self.agent_body.position
        cx = min(max(int(math.floor(p.x)), 0), self.width - 1)
        cy = min(max(int(math.floor(p.y)), 0), self.height - 1)
        if not self._occ[cy, cx]:
            self._cell = (cx, cy)
        v = self.agent_body.velocity
        return DriveResult((float(p.x), float(p.y)), (float(v.x), float(v.y)), tuple(log.contacts[k0:]),
                           n * h, cmd, log.touching)

    # ------------------------------------------------------------------ sensors

    def read_sensors(self, points=None, rng: np.random.Generator | None = None) -> np.ndarray:
        """(N, 8) readings in the grid's unit from each (x, y) point in world units (default:
        the agent's continuous centre); see :meth:`physics.sensors.RangeSensors.read_sensors`."""
        return self.sensors.read_sensors(points, rng)

    def sensor_rays(self, points=None, rng: np.random.Generator | None = None,
                    exact: bool = False) -> SensorRays:
        """Readings plus metric distances and hit points; see
        :meth:`physics.sensors.RangeSensors.sensor_rays`."""
        return self.sensors.sensor_rays(points, rng, exact)
