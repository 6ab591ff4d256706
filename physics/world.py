"""PhysicsWorld: a grid world as a pymunk space, a circular agent, and segment-query sensors.

It implements the rollout backend interface of :mod:`gridnav.backend` (``reset``, ``step``,
``cell``, ``position``, ``read_sensors``), so evaluation and recording take it in place of the
exact grid.

Geometry (world units are cells; x east, y north; cell (x, y) is [x, x+1) x [y, y+1)):

- every blocked cell lies on ``space.static_body``: each vertical stack of identical horizontal
  runs of blocked cells is one axis-aligned box (:func:`merged_rectangles`). The union of the
  boxes is exactly the union of the blocked cells, so every query sees the same geometry as one
  box per cell, with fewer shapes;
- four segments on the static body close the world's edges;
- the agent is a circle of ``agent_radius`` on a kinematic body, in its own collision category
  (:data:`AGENT_CATEGORY`); sensor queries use :data:`SENSOR_FILTER`, which skips it.

Controller (why a kinematic body): the only moving thing is the agent and everything it can hit
is static, so the exact first contact of a move is one swept-circle query,
``segment_query_first(centre, target, agent_radius)`` — continuous collision detection, which
cannot tunnel whatever the speed. The move then runs in fixed sub-steps of ``dt / substeps``
(one ``space.step`` each): the body moves at ``max_speed`` along the line, the last sub-step at
the speed that ends it exactly on the target or at the contact, and its final position is then
set exactly. ``Outcome.trajectory`` holds the sub-step centres on that line. It ends:

- ``arrived`` on the target centre (the last sub-step covers what is left);
- ``collision`` at first contact (the last sub-step ends exactly there, touching: overlap 0 up to
  rounding, never more than ``slop``), with the contact point on the obstacle's surface and the
  pymunk shape hit; the agent is put back on the centre of the cell it left;
- ``timeout`` when neither happens within ``step_timeout`` simulated seconds; the agent is put
  back too.

A dynamic body would need a mass, a contact callback (``space.on_collision`` in pymunk 7) and
would stop only after penetrating; the kinematic body plus the swept query gives the exact
contact and a blocked move that leaves the agent where it was.

Sensors: ray ``i`` (the direction order of :mod:`gridnav.directions`) is a segment query from the
point along (dx_i, dy_i). Reading (grid unit, free cells) = ``distance / step_length - 0.5``,
step length 1 (axis) or sqrt(2) (diagonal): from a cell centre, a ray with k free cells before the
first blocked cell (or the edge) meets it after k + 0.5 steps and reads exactly k, the grid's value.

The corner degeneracy, and the choice made here: a diagonal ray from a cell centre passes
exactly through lattice corners. A ray touching a blocked cell's corner is a hit (the cell is
there; a thin range beam would return from it). pymunk's zero-radius ``segment_query_first``
decides such a touch from a rounded interpolated point: measured here on random worlds, with the
ray's end at a distance that is not a power of two, 4-6% of the diagonal rays from cell centres
miss a vertex they pass through and read through the blocked cell. So the query finds the
first shape with a tiny radius, :data:`CORNER_EPS` (1e-9 cells: a swept circle that catches a
vertex it passes through whatever the rounding), and the distance is then computed exactly
from the hit box's edges (slab entry along the ray; with the ray's step vector of components
-1, 0 or 1 this is one subtraction). At cell centres the readings are therefore exact
(bit-equal to the grid's count where nothing grazes); a shape passed within 1e-9 of its corner
counts as touched. With ``ray_radius > 0`` the ray is a swept circle of that radius and its
distance is pymunk's own (the centre of the circle at first contact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from gridnav.backend import Outcome
from gridnav.directions import DX, DY, STEP_LENGTH
from gridnav.errors import ConfigError
from gridnav.world import GridWorld

from .config import PhysicsConfig

OBSTACLE_CATEGORY = 0b01
"""Collision category of the static shapes (obstacles and boundary)."""
AGENT_CATEGORY = 0b10
"""Collision category of the agent's circle."""
_ALL = pymunk.ShapeFilter.ALL_MASKS()
SENSOR_FILTER = pymunk.ShapeFilter(mask=_ALL ^ AGENT_CATEGORY)
"""Query filter of the sensors (and of the controller's sweep): everything but the agent."""
AGENT_FILTER = pymunk.ShapeFilter(categories=AGENT_CATEGORY, mask=_ALL ^ AGENT_CATEGORY)
"""The agent shape's own filter."""
OBSTACLE_FILTER = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
CORNER_EPS = 1e-9
"""Radius of the line sensor's query, world units: makes a touched corner a hit (see the
module docstring); the reported distance does not depend on it."""

_INF = math.inf
_DIRS = tuple((int(DX[i]), int(DY[i])) for i in range(8))
_STEP = STEP_LENGTH.astype(np.float64)
_UNIT = tuple((DX[i] / STEP_LENGTH[i], DY[i] / STEP_LENGTH[i]) for i in range(8))
_DIRVEC = np.stack([DX, DY], axis=1).astype(np.float64)


def merged_rectangles(occupancy) -> list[tuple[int, int, int, int]]:
    """Blocked cells of ``occupancy[y, x]`` as disjoint boxes (x0, y0, x1, y1), world units.

    Each row's maximal runs of blocked cells are stacked upward while the run above has the same
    x extent; the boxes cover exactly the blocked cells. Sorted by (y0, x0).
    """
    rows = np.asarray(occupancy, dtype=bool).tolist()
    done: list[list[int]] = []
    open_: dict[tuple[int, int], list[int]] = {}
    for y, row in enumerate(rows):
        nxt = {}
        x, w = 0, len(row)
        while x < w:
            if not row[x]:
                x += 1
                continue
            x0 = x
            while x < w and row[x]:
                x += 1
            box = open_.pop((x0, x), None)
            if box is None:
                box = [x0, y, x, y + 1]
            else:
                box[3] = y + 1
            nxt[(x0, x)] = box
        done.extend(open_.values())
        open_ = nxt
    done.extend(open_.values())
    return sorted((tuple(b) for b in done), key=lambda b: (b[1], b[0]))  # type: ignore[misc]


@dataclass(frozen=True)
class SensorRays:
    """The 8 rays from each of N points (direction order N, NE, ..., NW)."""

    origins: np.ndarray
    """(N, 2) ray origins, world units."""
    readings: np.ndarray
    """(N, 8) readings in the grid's unit (free cells): distance / step length - 0.5."""
    distances: np.ndarray
    """(N, 8) measured distances, world units (after ray thickness, range and noise)."""
    hit_points: np.ndarray
    """(N, 8, 2) where each ray ends: origin + distance along the ray, world units."""
    hit: np.ndarray
    """(N, 8) bool: the ray met an obstacle or the world's edge within range (False: it reads
    the range)."""
    noiseless: np.ndarray | None = None
    """(N, 8) the readings before noise (after thickness and range), grid unit."""
    exact: np.ndarray | None = None
    """(N, 8) the geometric reading: a line ray, unlimited range, no noise (grid unit); only
    when asked for."""


class PhysicsWorld:
    """A :class:`gridnav.GridWorld` as a pymunk space with a circular agent.

    ``world``: the grid world; ``config``: a :class:`PhysicsConfig` (None: defaults); ``rng``:
    the ``numpy.random.Generator`` that draws sensor noise (required when
    ``config.sensor_noise_std > 0``; nothing else draws).

    Attributes: ``world``, ``config``, ``rng``, ``space`` (the pymunk Space), ``obstacles``
    (the box shapes), ``boundary`` (the four edge segments: south, east, north, west),
    ``agent_body`` (kinematic) and ``agent_shape`` (the circle).
    """

    def __init__(self, world: GridWorld, config: PhysicsConfig | None = None,
                 rng: np.random.Generator | None = None):
        if not isinstance(world, GridWorld):
            raise ConfigError("world", type(world).__name__, "a gridnav.GridWorld")
        config = PhysicsConfig() if config is None else config
        if not isinstance(config, PhysicsConfig):
            raise ConfigError("config", type(config).__name__, "a physics.PhysicsConfig or None")
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise ConfigError("rng", type(rng).__name__, "a numpy.random.Generator or None")
        if config.sensor_noise_std > 0 and rng is None:
            raise ConfigError("rng", None, "a numpy.random.Generator when sensor_noise_std > 0")
        self.world = world
        self.config = config
        self.rng = rng
        occ = np.ascontiguousarray(world.occupancy, dtype=bool)
        self._occ = occ
        h, w = occ.shape
        self.width, self.height = w, h

        space = pymunk.Space()
        space.collision_slop = config.slop
        static = space.static_body
        self.rectangles = merged_rectangles(occ)
        self.obstacles = tuple(pymunk.Poly.create_box_bb(static, pymunk.BB(*r)) for r in self.rectangles)
        edges = (((0, 0), (w, 0)), ((w, 0), (w, h)), ((w, h), (0, h)), ((0, h), (0, 0)))
        self.boundary = tuple(pymunk.Segment(static, a, b, 0.0) for a, b in edges)
        # the region beyond each edge, as a box, for the exact distance of a hit
        beyond = ((-_INF, -_INF, _INF, 0.0), (float(w), -_INF, _INF, _INF),
                  (-_INF, float(h), _INF, _INF), (-_INF, -_INF, 0.0, _INF))
        self._box: dict[pymunk.Shape, tuple[float, float, float, float]] = {}
        for shape, r in zip(self.obstacles, self.rectangles):
            self._box[shape] = tuple(float(v) for v in r)  # type: ignore[assignment]
        for shape, r in zip(self.boundary, beyond):
            self._box[shape] = r
        for shape in self._box:
            shape.filter = OBSTACLE_FILTER
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        circle = pymunk.Circle(body, config.agent_radius)
        circle.filter = AGENT_FILTER
        space.add(*self.obstacles, *self.boundary, body, circle)
        self.space, self.agent_body, self.agent_shape = space, body, circle

        reach = float(max(w, h) + 1)  # steps: leaves the world from any point inside it
        self._reach = reach
        self._rays = tuple((dx, dy, reach * dx, reach * dy) for dx, dy in _DIRS)
        if config.sensor_range is None:
            self._range_steps = np.full(8, _INF)
        else:
            self._range_steps = config.sensor_range / _STEP
        self._plain = config.ray_radius == 0.0 and config.sensor_range is None and config.sensor_noise_std == 0.0
        self._h = config.substep_dt
        self._delta = config.substep_travel
        self._max_substeps = max(1, math.floor(config.step_timeout / self._h + 1e-9))
        self._cell = (0, 0)
        self.reset(world.start)

    # ------------------------------------------------------------------ state

    @property
    def cell(self) -> tuple[int, int]:
        """The agent's cell (x, y): the last cell it arrived on."""
        return self._cell

    @property
    def position(self) -> tuple[float, float]:
        """The agent's centre, world units."""
        p = self.agent_body.position
        return float(p.x), float(p.y)

    def shape_box(self, shape) -> tuple[float, float, float, float] | None:
        """(x0, y0, x1, y1) of an obstacle shape, world units; for an edge segment, the region
        beyond the edge (infinite sides); None for a shape that is not this world's."""
        return self._box.get(shape)

    def reset(self, cell=None) -> None:
        """Put the agent at rest on the centre of ``cell`` (default: the world's start)."""
        cell = self.world.start if cell is None else cell
        try:
            x, y = (int(v) for v in cell)
            ok = all(float(v) == int(v) for v in cell)
        except (TypeError, ValueError):
            ok = False
        if not ok or not (0 <= x < self.width and 0 <= y < self.height) or self._occ[y, x]:
            raise ConfigError("cell", cell, f"a free (x, y) cell inside the {self.width}x{self.height} grid")
        self._cell = (x, y)
        self.agent_body.position = (x + 0.5, y + 0.5)
        self.agent_body.velocity = (0.0, 0.0)
        self.space.reindex_shapes_for_body(self.agent_body)

    # ------------------------------------------------------------------ moves

    def step(self, action: int) -> Outcome:
        """Drive the agent from its cell centre toward the neighbour in direction ``action``."""
        if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < 8:
            raise ConfigError("action", action, "an integer in [0, 7]")
        a = int(action)
        x, y = self._cell
        dx, dy = _DIRS[a]
        ux, uy = _UNIT[a]
        length = float(_STEP[a])
        cx, cy = x + 0.5, y + 0.5
        hit = self.space.segment_query_first((cx, cy), (cx + dx, cy + dy), self.config.agent_radius,
                                             SENSOR_FILTER)
        stop = hit.alpha * length if hit is not None else _INF
        end = min(stop, length)
        delta, h = self._delta, self._h
        # sub-steps: full ones of `delta` while they stay short of the end, then one that
        # reaches it exactly (arrival or first contact); a time-out cuts the sequence
        full = max(0, math.ceil(end / delta - 1e-9) - 1)
        n = min(full + 1, self._max_substeps)
        reached = n == full + 1
        body, space_step = self.agent_body, self.space.step
        speed = delta / h
        body.velocity = (ux * speed, uy * speed)
        for _ in range(min(n, full)):
            space_step(h)
        if reached:
            last = (end - full * delta) / h
            body.velocity = (ux * last, uy * last)
            space_step(h)
        body.velocity = (0.0, 0.0)
        pts = [(cx + (k * delta) * ux, cy + (k * delta) * uy) for k in range(n + 1)]
        pts[0] = (cx, cy)
        if reached:
            pts[-1] = (cx + dx, cy + dy) if stop >= length else (cx + end * ux, cy + end * uy)
        trajectory = np.array(pts)
        sim_time = n * h
        if reached and stop >= length:
            self._cell = (x + dx, y + dy)
            body.position = (cx + dx, cy + dy)
            self.space.reindex_shapes_for_body(body)
            return Outcome("arrived", self._cell, sim_time=sim_time, trajectory=trajectory)
        body.position = (cx, cy)
        self.space.reindex_shapes_for_body(body)
        if reached:
            pt = hit.point
            return Outcome("collision", self._cell, (float(pt.x), float(pt.y)), hit.shape, sim_time, trajectory)
        return Outcome("timeout", self._cell, sim_time=sim_time, trajectory=trajectory)

    # ------------------------------------------------------------------ sensors

    def _points(self, points) -> tuple[np.ndarray | None, list, bool]:
        """(array or None, list of (x, y), whether any point may lie inside an obstacle)."""
        if points is None:  # the agent's centre: never inside an obstacle
            p = self.agent_body.position
            return None, [(p.x, p.y)], False
        pts = np.asarray(points, dtype=np.float64)
        if pts.shape == (2,):
            pts = pts[None, :]
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ConfigError("points", f"shape {pts.shape}", "an (N, 2) array of (x, y) world coordinates")
        bad = ~(np.isfinite(pts).all(axis=1) & (pts[:, 0] > 0) & (pts[:, 0] < self.width)
                & (pts[:, 1] > 0) & (pts[:, 1] < self.height))
        if bad.any():
            raise ConfigError("points", tuple(pts[np.argmax(bad)].tolist()),
                              f"world coordinates strictly inside (0, {self.width}) x (0, {self.height})")
        return pts, pts.tolist(), True

    def _in_obstacle(self, pts: np.ndarray) -> np.ndarray:
        # points are validated > 0 and < the size, so truncation is floor
        return self._occ[pts[:, 1].astype(np.int64), pts[:, 0].astype(np.int64)]

    def _line_steps(self, pts: list) -> list:
        """Distance to the first touch along each line ray, in steps (N*8 floats): the query
        names the first shape touched, the hit box's edges give the exact distance (the
        entry of the ray into the box: one subtraction per axis, the larger one for a
        diagonal). Unrolled over the 8 directions: this loop is the sensor's whole cost."""
        query = self.space.segment_query_first
        box = self._box
        flt = SENSOR_FILTER
        eps = CORNER_EPS
        r = self._reach
        out: list = []
        put = out.append
        for ox, oy in pts:
            p = (ox, oy)
            try:
                b = box[query(p, (ox, oy + r), eps, flt).shape]  # N
                put(b[1] - oy)
                b = box[query(p, (ox + r, oy + r), eps, flt).shape]  # NE
                tx, ty = b[0] - ox, b[1] - oy
                put(tx if tx > ty else ty)
                b = box[query(p, (ox + r, oy), eps, flt).shape]  # E
                put(b[0] - ox)
                b = box[query(p, (ox + r, oy - r), eps, flt).shape]  # SE
                tx, ty = b[0] - ox, oy - b[3]
                put(tx if tx > ty else ty)
                b = box[query(p, (ox, oy - r), eps, flt).shape]  # S
                put(oy - b[3])
                b = box[query(p, (ox - r, oy - r), eps, flt).shape]  # SW
                tx, ty = ox - b[2], oy - b[3]
                put(tx if tx > ty else ty)
                b = box[query(p, (ox - r, oy), eps, flt).shape]  # W
                put(ox - b[2])
                b = box[query(p, (ox - r, oy + r), eps, flt).shape]  # NW
                tx, ty = ox - b[2], b[1] - oy
                put(tx if tx > ty else ty)
            except AttributeError:  # a ray that met nothing (not expected inside the closed world)
                del out[len(out) - len(out) % 8:]
                out.extend(self._line_steps_checked(ox, oy))
        return out

    def _line_steps_checked(self, ox: float, oy: float) -> list:
        """:meth:`_line_steps` for one point, tolerating rays that meet nothing (inf)."""
        query = self.space.segment_query_first
        out = []
        for dx, dy, ex, ey in self._rays:
            hit = query((ox, oy), (ox + ex, oy + ey), CORNER_EPS, SENSOR_FILTER)
            if hit is None:
                out.append(_INF)
                continue
            x0, y0, x1, y1 = self._box[hit.shape]
            tx = x0 - ox if dx > 0 else (ox - x1 if dx < 0 else -_INF)
            ty = y0 - oy if dy > 0 else (oy - y1 if dy < 0 else -_INF)
            t = tx if tx > ty else ty
            out.append(t if t > 0.0 else 0.0)
        return out

    def _thick_steps(self, pts: list) -> list:
        """Distance along each ray at which a circle of ``ray_radius`` swept along it first
        touches something, in steps (N*8 floats)."""
        query = self.space.segment_query_first
        r = self.config.ray_radius
        flt = SENSOR_FILTER
        reach = self._reach
        out: list = []
        put = out.append
        for ox, oy in pts:
            p = (ox, oy)
            for _, _, ex, ey in self._rays:
                hit = query(p, (ox + ex, oy + ey), r, flt)
                put(_INF if hit is None else hit.alpha * reach)
        return out

    def _steps(self, points, want_exact: bool):
        """(origins array or None, origins list, t, line): distances in steps along each ray as
        measured (thick or line), and the line distances when asked for (or when the ray is a
        line)."""
        pts, lst, check = self._points(points)
        n = len(lst)
        line_ray = self.config.ray_radius == 0.0
        line = None
        if want_exact or line_ray:
            # never negative (a box entered before the origin can only be one the point touches)
            line = np.maximum(np.array(self._line_steps(lst)).reshape(n, 8), 0.0)
        t = line if line_ray else np.array(self._thick_steps(lst)).reshape(n, 8)
        if check:
            inside = self._in_obstacle(pts)
            if inside.any():
                t[inside] = 0.0
                if line is not None:
                    line[inside] = 0.0
        return pts, lst, t, line

    def _noisy_steps(self, t: np.ndarray, rng) -> np.ndarray:
        rng = self.rng if rng is None else rng
        if not isinstance(rng, np.random.Generator):
            raise ConfigError("rng", rng, "a numpy.random.Generator when sensor_noise_std > 0")
        d = t * _STEP + rng.normal(0.0, self.config.sensor_noise_std, size=t.shape)
        hi = self._range_steps * _STEP
        return np.clip(d, 0.0, hi) / _STEP

    def read_sensors(self, points=None, rng: np.random.Generator | None = None) -> np.ndarray:
        """(N, 8) readings in the grid's unit from each (x, y) point in world units (default:
        the agent's centre). ``rng`` overrides the world's generator for the noise draw.

        Points must lie strictly inside the world (ConfigError otherwise). A point inside a
        blocked cell (or on its west or south edge) reads distance 0 on every ray (-0.5 in grid
        units); a point exactly on an obstacle's east or north edge is not defined (a ray
        starting on a shape's surface does not see that shape). The agent's centre is always at
        least ``agent_radius`` from every obstacle."""
        if points is None and self._plain:  # the rollout's call: a line ray, no range, no noise
            c = self.agent_body.position
            t = np.array(self._line_steps(((c.x, c.y),)))
            t -= 0.5
            return t.reshape(1, 8)
        _, _, t, _ = self._steps(points, False)
        if self.config.sensor_range is not None:
            t = np.minimum(t, self._range_steps)
        if self.config.sensor_noise_std > 0:
            t = self._noisy_steps(t, rng)
        return t - 0.5

    def sensor_rays(self, points=None, rng: np.random.Generator | None = None,
                    exact: bool = False) -> SensorRays:
        """Readings plus metric distances and hit points (for recordings); ``exact`` adds the
        geometric line reading (what the grid would be compared with, before range, thickness
        and noise)."""
        pts, lst, t, line = self._steps(points, exact)
        pts = np.array(lst, dtype=np.float64).reshape(-1, 2) if pts is None else pts
        hit = t <= self._range_steps
        t = np.minimum(t, self._range_steps)
        noiseless = t - 0.5
        if self.config.sensor_noise_std > 0:
            t = self._noisy_steps(t, rng)
        dist = t * _STEP
        ends = pts[:, None, :] + t[:, :, None] * _DIRVEC[None, :, :]
        return SensorRays(pts, t - 0.5, dist, ends, hit, noiseless, None if line is None else line - 0.5)
