"""Range sensors of a physics world: segment queries through its pymunk space.

Sensors: ray ``j`` of ``n`` (8, 16 or 32; the bearings of :func:`gridnav.sensors.ray_angles`,
ray ``i`` of 8 along direction i of :mod:`gridnav.directions`) is a segment query from the point
along its step vector (:func:`gridnav.sensors.ray_vectors`). Reading (grid unit) = ``distance /
step_length - 0.5``, step length L = 1 / max(|sin|, |cos|) (1 on the axes, sqrt(2) on the
diagonals): from a cell centre, a lattice ray with k free cells before the first blocked cell
(or the edge) meets it after k + 0.5 steps and reads exactly k, the grid's value; any other ray
reads the grid's d / L - 1/2 (:mod:`gridnav.sensors`), bit-equal where nothing grazes it (the
entry into the hit box is computed the way the grid's traversal computes it: the distance to
the box's face over the step vector's component).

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

from gridnav.directions import DX, DY, STEP_LENGTH
from gridnav.errors import ConfigError
from gridnav.sensors import check_rays, ray_vectors, step_lengths

from .config import PhysicsConfig
from .geometry import SENSOR_FILTER

CORNER_EPS = 1e-9
"""Radius of the line sensor's query, world units: makes a touched corner a hit (see the
module docstring); the reported distance does not depend on it."""

_INF = math.inf
_STEP = STEP_LENGTH.astype(np.float64)
_DIRVEC = np.stack([DX, DY], axis=1).astype(np.float64)
_DIRS = tuple((int(DX[i]), int(DY[i])) for i in range(8))


@dataclass(frozen=True)
class SensorRays:
    """The n rays (8, 16 or 32; ray j at bearing j * 2*pi/n clockwise from north) from each of N
    points; the arrays below show n = 8."""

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



class RangeSensors:
    """The range sensors of one world (``rays`` of them: 8, 16 or 32), read from any points or
    from the agent's centre.

    ``space``: the world's pymunk space; ``box``: each static shape's (x0, y0, x1, y1) (the region
    beyond an edge segment for the boundary); ``occupancy``: ``[y, x]`` blocked cells;
    ``agent_body``: the body whose centre is the default origin; ``rng``: the sensor noise stream
    (a ``numpy.random.Generator``, or None when ``config.sensor_noise_std`` is 0).
    """

    def __init__(self, space: pymunk.Space, box: dict, occupancy: np.ndarray, config: PhysicsConfig,
                 agent_body: pymunk.Body, rng: np.random.Generator | None, rays: int = 8):
        self.space, self._box, self._occ, self.config = space, box, occupancy, config
        self.agent_body, self.rng = agent_body, rng
        self.rays = n = check_rays(rays)
        self.height, self.width = occupancy.shape
        reach = float(max(self.width, self.height) + 1)  # steps: leaves the world from any point inside it
        self._reach = reach
        if n == 8:
            self._step, self._vec = _STEP, _DIRVEC
            self._rays = tuple((dx, dy, reach * dx, reach * dy) for dx, dy in _DIRS)
        else:
            self._step, self._vec = step_lengths(n), ray_vectors(n)
            self._rays = tuple((vx, vy, reach * vx, reach * vy) for vx, vy in self._vec.tolist())
        if config.sensor_range is None:
            self._range_steps = np.full(n, _INF)
        else:
            self._range_steps = config.sensor_range / self._step
        self._plain = config.ray_radius == 0.0 and config.sensor_range is None and config.sensor_noise_std == 0.0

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
        diagonal). Unrolled over the 8 directions: this loop is the sensor's whole cost. With 16
        or 32 rays, :meth:`_line_steps_checked` per point."""
        if self.rays != 8:
            return [t for ox, oy in pts for t in self._line_steps_checked(ox, oy)]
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
        """:meth:`_line_steps` for one point, tolerating rays that meet nothing (inf): the entry
        into the hit box along step vector (dx, dy) is the larger of (face - origin) / component
        over the axes the ray moves along (for the 8 rays, components -1, 0, 1, the same
        subtraction as :meth:`_line_steps`)."""
        query = self.space.segment_query_first
        out = []
        for dx, dy, ex, ey in self._rays:
            hit = query((ox, oy), (ox + ex, oy + ey), CORNER_EPS, SENSOR_FILTER)
            if hit is None:
                out.append(_INF)
                continue
            x0, y0, x1, y1 = self._box[hit.shape]
            if self.rays == 8:
                tx = x0 - ox if dx > 0 else (ox - x1 if dx < 0 else -_INF)
                ty = y0 - oy if dy > 0 else (oy - y1 if dy < 0 else -_INF)
            else:  # (k + 1/2) / |component| from a cell centre: the grid traversal's own expression
                tx = (x0 - ox) / dx if dx > 0 else ((ox - x1) / -dx if dx < 0 else -_INF)
                ty = (y0 - oy) / dy if dy > 0 else ((oy - y1) / -dy if dy < 0 else -_INF)
            t = tx if tx > ty else ty
            out.append(t if t > 0.0 else 0.0)
        return out

    def _thick_steps(self, pts: list) -> list:
        """Distance along each ray at which a circle of ``ray_radius`` swept along it first
        touches something, in steps (N*rays floats)."""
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
            line = np.maximum(np.array(self._line_steps(lst)).reshape(n, self.rays), 0.0)
        t = line if line_ray else np.array(self._thick_steps(lst)).reshape(n, self.rays)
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
        d = t * self._step + rng.normal(0.0, self.config.sensor_noise_std, size=t.shape)
        hi = self._range_steps * self._step
        return np.clip(d, 0.0, hi) / self._step

    def read_sensors(self, points=None, rng: np.random.Generator | None = None) -> np.ndarray:
        """(N, rays) readings in the grid's unit from each (x, y) point in world units (default:
        the agent's centre). ``rng`` overrides the world's generator for the noise draw.

        Points must lie strictly inside the world (ConfigError otherwise). A point inside a
        blocked cell (or on its west or south edge) reads distance 0 on every ray (-0.5 in grid
        units); a point exactly on an obstacle's east or north edge is not defined (a ray
        starting on a shape's surface does not see that shape). The agent's centre is always at
        least ``agent_radius - slop`` from every obstacle."""
        if points is None and self._plain:  # the rollout's call: a line ray, no range, no noise
            c = self.agent_body.position
            t = np.array(self._line_steps(((c.x, c.y),)))
            t -= 0.5
            return t.reshape(1, self.rays)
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
        dist = t * self._step
        ends = pts[:, None, :] + t[:, :, None] * self._vec[None, :, :]
        return SensorRays(pts, t - 0.5, dist, ends, hit, noiseless, None if line is None else line - 0.5)

