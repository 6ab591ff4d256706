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

The corner rule, and how it is kept: a ray stops at the first point where it touches a blocked
cell's closed box or the world's edge. A touched corner is a hit (the cell is there; a thin
range beam would return from it), whether the ray enters the cell through it or only grazes it;
a ray beside a corner, by however little, goes on; a point on a blocked cell (inside it or on
its boundary) reads 0 on every ray. The reading is the entry into the box it touches, by the
grid traversal's expression for a face ((face - origin) / component); through a corner, the
larger of the two faces' values; where several boxes are touched at the same point, the least.

pymunk decides a touch from rounded arithmetic. Each ray first asks ``segment_query_first``
with a tiny radius, :data:`CORNER_EPS` (1e-9 cells), and computes the distance from the hit
box's faces; that answer is exact unless the ray passes close to a lattice point (the corners
of every box and of the edge are lattice points). There it is not: the BB tree's slab test
rejects a box touched only at its corner, and the vertex test's quadratic, ``qb^2 - qa (|da|^2
- r^2)``, cancels to noise (a few 1e-8 of the distance to the vertex), so a ray through a corner
can miss the box it enters there and read through it (measured before this rule: 1.1-1.4% of
the rays from points on lattice diagonals off cell centres) or catch a corner it passes beside
by less than about 1e-8 (and read short). So
every ray that passes within ``NEAR * reach`` (1e-6 times the query's length in steps) of a
lattice point before its first answer, or starts that close to a grid line, or met nothing, is
redone exactly (:meth:`RangeSensors._exact_steps`): the candidate shapes are those a segment
query reports along the ray and those within that distance of each such lattice point
(``point_query``, which sees a box at its own corner whatever the ray's rounding); each
candidate's box is cut by slabs, every comparison of two crossing times decided exactly
(:func:`physics.raycast.cross_sign`: floats where they differ by more than their rounding, else
an error-free sum of products). A lattice diagonal from an exact cell centre is not redone:
there pymunk decides corners exactly (half-integer offsets and an integer query length: the
vertex test's terms are exact, the slab test's two axes round alike), so readings at cell
centres are the same bits as before, and as the grid's wherever nothing grazes.
:mod:`physics.raycast` casts the same rule over the occupancy grid without pymunk, for the
batched vector envs, and is tested equal to this sensor bit for bit.

With ``ray_radius > 0`` the ray is a swept circle of that radius and its distance is pymunk's
own (the centre of the circle at first contact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
from numba import njit

from gridnav.directions import DX, DY, STEP_LENGTH
from gridnav.errors import ConfigError
from gridnav.sensors import check_rays, ray_vectors, step_lengths

from .config import PhysicsConfig
from .geometry import SENSOR_FILTER
from .raycast import cross_sign

CORNER_EPS = 1e-9
"""Radius of the line sensor's query, world units (see the module docstring); the reported
distance does not depend on it."""
NEAR = 1e-6
"""Where pymunk's answer is not taken as it is: within ``NEAR * reach`` (reach: the query's
length in steps, the world's larger side + 1) of a lattice point, or of a grid line at the
origin (the module docstring)."""

_INF = math.inf
_STEP = STEP_LENGTH.astype(np.float64)
_DIRVEC = np.stack([DX, DY], axis=1).astype(np.float64)
_DIRS = tuple((int(DX[i]), int(DY[i])) for i in range(8))


@njit(cache=True)
def _lattice_near(ox, oy, vx, vy, s_end, d, out) -> int:
    """Fill ``out[:m]`` with the lattice points (x, y) lying within ``d`` of the ray from (ox, oy)
    along (vx, vy) up to ``s_end`` steps, in order along it (with a few up to 2d); returns m (at
    most len(out)). Walks the grid lines across the ray's major axis: a lattice point within d
    of the ray is within d * sqrt(2) of it along that line."""
    major_x = abs(vx) >= abs(vy)
    o, p, v, w = (ox, oy, vx, vy) if major_x else (oy, ox, vy, vx)
    s = 1.0 if v > 0.0 else -1.0
    k = float(round(o))
    if abs(o - k) > d:  # the first line ahead of the origin
        k = math.floor(o) + 1.0 if s > 0.0 else math.ceil(o) - 1.0
    m = 0
    while m < out.shape[0] and (k - o) / v <= s_end:
        q = p + (k - o) * (w / v)
        r = float(round(q))
        if abs(q - r) <= 2.0 * d:
            out[m, 0], out[m, 1] = (k, r) if major_x else (r, k)
            m += 1
        k += s
    return m


@njit(cache=True)
def _doubtful(pts, vec, t, d, out):
    """``out[k, j]``: whether ray j from point k needs the exact path (the module docstring): its
    first query met nothing (or a shape behind the point), the point lies within ``d`` of a grid
    line, or the ray passes within ``d`` of a lattice point before its reading ``t[k, j]``
    (steps). A lattice diagonal from an exact cell centre is exempt (the module docstring)."""
    scratch = np.empty((1, 2))
    for k in range(pts.shape[0]):
        ox = pts[k, 0]
        oy = pts[k, 1]
        online = min(abs(ox - round(ox)), abs(oy - round(oy))) <= d
        centre = ox - math.floor(ox) == 0.5 and oy - math.floor(oy) == 0.5
        for j in range(vec.shape[0]):
            vx = vec[j, 0]
            vy = vec[j, 1]
            if online or not 0.0 <= t[k, j] < math.inf:
                out[k, j] = True
            elif vx == 0.0 or vy == 0.0 or (centre and abs(vx) == abs(vy)):
                out[k, j] = False  # off every grid line, an axis ray passes no lattice point
            else:
                out[k, j] = _lattice_near(ox, oy, vx, vy, t[k, j] + d, d, scratch) > 0


def _face(face, o, v):
    """Steps to the grid line ``face`` along one axis (v != 0): :func:`physics.raycast.face_time`'s
    expression (and the first-shape path's), the same float."""
    return (face - o) / v if v > 0.0 else (o - face) / -v


def _order(X, Y, ox, oy, vx, vy) -> int:
    """:func:`physics.raycast.cross_sign` (which of x = X, y = Y the ray crosses first, exactly),
    decided here in floats where the two times differ by more than their rounding."""
    tx, ty = _face(X, ox, vx), _face(Y, oy, vy)
    margin = 1e-15 * max(abs(tx), abs(ty))
    if tx - ty > margin:
        return 1
    if ty - tx > margin:
        return -1
    return cross_sign(X, Y, ox, oy, vx, vy)


def _touch(box, ox, oy, vx, vy):
    """(axis, face, steps) of the ray's first touch of the closed box (x0, y0, x1, y1) (infinite
    sides for the region beyond an edge), or None: the slabs' entries and exits compared exactly
    (:func:`_order`); the entry is through the grid line axis = face (0: x = face, 1: y = face),
    steps its float (the larger of both through a corner). The origin is not on the box."""
    x0, y0, x1, y1 = box
    if vx == 0.0:
        if not x0 <= ox <= x1:
            return None
        ex = lx = None
    else:
        ex, lx = (x0, x1) if vx > 0.0 else (x1, x0)
        if (lx < ox) if vx > 0.0 else (lx > ox):
            return None  # behind the origin
    if vy == 0.0:
        if not y0 <= oy <= y1:
            return None
        ey = ly = None
    else:
        ey, ly = (y0, y1) if vy > 0.0 else (y1, y0)
        if (ly < oy) if vy > 0.0 else (ly > oy):
            return None
    # an infinite entry face never decides, an infinite exit never cuts the other slab short
    ex = ex if ex is not None and -_INF < ex < _INF else None
    ey = ey if ey is not None and -_INF < ey < _INF else None
    if ex is not None and ly is not None and -_INF < ly < _INF and _order(ex, ly, ox, oy, vx, vy) > 0:
        return None  # enters the x slab after leaving the y slab
    if ey is not None and lx is not None and -_INF < lx < _INF and _order(lx, ey, ox, oy, vx, vy) < 0:
        return None
    if ey is None:
        return 0, ex, _face(ex, ox, vx)
    if ex is None:
        return 1, ey, _face(ey, oy, vy)
    c = _order(ex, ey, ox, oy, vx, vy)
    tx, ty = _face(ex, ox, vx), _face(ey, oy, vy)
    return (0, ex, tx) if c > 0 else ((1, ey, ty) if c < 0 else (0, ex, max(tx, ty)))


def _earlier(a, b, ox, oy, vx, vy) -> int:
    """The exact sign of time(a) - time(b) for two touches of :func:`_touch`."""
    if a[0] == b[0]:
        v = vx if a[0] == 0 else vy
        return (a[1] > b[1]) - (a[1] < b[1]) if v > 0.0 else (a[1] < b[1]) - (a[1] > b[1])
    if a[0] == 0:
        return _order(a[1], b[1], ox, oy, vx, vy)
    return -_order(b[1], a[1], ox, oy, vx, vy)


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
        self._near = NEAR * reach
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

    def _on_obstacle(self, pts: np.ndarray) -> np.ndarray:
        """(N,) whether each point lies in a closed blocked cell: inside one or on its boundary."""
        occ = self._occ
        fx, fy = np.floor(pts[:, 0]), np.floor(pts[:, 1])
        ix, iy = fx.astype(np.int64), fy.astype(np.int64)  # points are validated inside the grid
        ex, ey = pts[:, 0] == fx, pts[:, 1] == fy  # on a grid line: the cell before it too (ix, iy >= 1)
        jx, jy = np.where(ex, ix - 1, ix), np.where(ey, iy - 1, iy)
        return occ[iy, ix] | occ[iy, jx] | occ[jy, ix] | occ[jy, jx]

    def _line(self, pts: list, skip: np.ndarray | None = None) -> np.ndarray:
        """(N, rays) steps of the line rays from each (x, y) of ``pts``: pymunk's first-shape
        queries (:meth:`_line_steps`), and :meth:`_exact_steps` for every ray they cannot be
        trusted on (:func:`_doubtful`); ``skip``: points not to redo (they read 0 anyway)."""
        n = len(pts)
        t = np.array(self._line_steps(pts)).reshape(n, self.rays)
        arr = np.array(pts, dtype=np.float64).reshape(n, 2)
        doubt = np.empty(t.shape, dtype=np.bool_)
        _doubtful(arr, self._vec, t, self._near, doubt)
        if skip is not None:
            doubt[skip] = False
        for k, j in zip(*np.nonzero(doubt)):
            t[k, j] = self._exact_steps(pts[k][0], pts[k][1], int(j), float(t[k, j]))
        return t

    def _exact_steps(self, ox: float, oy: float, j: int, first: float) -> float:
        """Steps of line ray j from (ox, oy) (not on a blocked cell) to the first shape it touches,
        decided exactly on the boxes of the shapes pymunk finds near it: those a segment query
        reports up to just past ``first`` (the first-shape query's steps; the whole ray when
        nothing touches that far), those within ``near`` of the origin beside a grid line, and
        those within ``near`` of each lattice point that lies within ``near`` of the ray before
        the first touch found."""
        vx, vy = float(self._vec[j, 0]), float(self._vec[j, 1])
        near, reach, space = self._near, self._reach, self.space
        shapes: set = set()
        if min(abs(ox - round(ox)), abs(oy - round(oy))) <= near:
            shapes.update(q.shape for q in space.point_query((ox, oy), 2.0 * near, SENSOR_FILTER))
        best = self._first(shapes, None, ox, oy, vx, vy)
        for limit in (first + 4.0 * near, reach):
            if not 0.0 <= limit <= reach:  # (the first-shape steps can be -inf or inf)
                limit = reach
            end = (ox + limit * vx, oy + limit * vy)
            found = {q.shape for q in space.segment_query((ox, oy), end, CORNER_EPS, SENSOR_FILTER)} - shapes
            shapes |= found
            best = self._first(found, best, ox, oy, vx, vy)
            bound = limit if best is None else min(best[2], limit)
            lattice = np.empty((int(bound) + 3, 2))
            for px, py in lattice[:_lattice_near(ox, oy, vx, vy, bound + near, near, lattice)].tolist():
                if best is not None and (_face(px, ox, vx) if abs(vx) >= abs(vy)
                                         else _face(py, oy, vy)) > best[2] + 2.0 * near:
                    break  # this lattice point lies beyond the first touch (steps along the major axis)
                found = {q.shape for q in space.point_query((px, py), near, SENSOR_FILTER)} - shapes
                shapes |= found
                best = self._first(found, best, ox, oy, vx, vy)
            if best is not None and best[2] <= limit:
                return best[2]
        return _INF

    def _first(self, shapes, best, ox, oy, vx, vy):
        """The earliest of ``best`` and the touches of ``shapes`` (each (axis, face, steps): the
        entry's exact time is that of the grid line axis = face; steps its float, the least of
        those entered at the same exact time)."""
        for shape in shapes:
            hit = _touch(self._box[shape], ox, oy, vx, vy)
            if hit is None:
                continue
            c = -1 if best is None else _earlier(hit, best, ox, oy, vx, vy)
            if c < 0:
                best = hit
            elif c == 0 and hit[2] < best[2]:
                best = (best[0], best[1], hit[2])
        return best

    def _line_steps(self, pts: list) -> list:
        """Distance to the first touch along each line ray, in steps (N*8 floats): the query
        names the first shape touched, the hit box's edges give the exact distance (the
        entry of the ray into the box: one subtraction per axis, the larger one for a
        diagonal); right wherever the ray passes no lattice point closely (:meth:`_line` redoes
        the others). Unrolled over the 8 directions: this loop is the sensor's whole cost away
        from lattice diagonals. With 16 or 32 rays, :meth:`_line_steps_checked` per point."""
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
        inside = self._on_obstacle(pts) if check else None
        if want_exact or line_ray:
            # never negative (a box entered before the origin can only be one the point touches)
            line = np.maximum(self._line(lst, inside), 0.0)
        t = line if line_ray else np.array(self._thick_steps(lst)).reshape(n, self.rays)
        if check:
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

        Points must lie strictly inside the world (ConfigError otherwise). A point in a blocked
        cell or on its boundary (an edge or a corner) reads distance 0 on every ray (-0.5 in grid
        units). The agent's centre is always at least ``agent_radius - slop`` from every
        obstacle."""
        if points is None and self._plain:  # the rollout's call: a line ray, no range, no noise
            c = self.agent_body.position
            t = self._line([(c.x, c.y)])
            t -= 0.5
            return t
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

