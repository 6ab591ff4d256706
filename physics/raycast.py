"""The fast exact line caster over an occupancy grid (numba; no pymunk), for the batched envs.

It reads what :class:`physics.sensors.RangeSensors` reads for a zero-radius ray without noise or
range limit, from any point, on the same static geometry: the blocked cells of ``occupancy[y,
x]`` as closed unit squares, and the world's edge (everything outside the grid is blocked, as
the physics world's four edge segments close it). The rays are those of
:func:`gridnav.sensors.ray_vectors` (ray j of n at bearing j * 2*pi/n clockwise from north);
readings are in the sensor's unit, distance / step length - 1/2 (steps along the step vector,
minus one half).

The rule both casters keep (the module docstring of :mod:`physics.sensors`): a ray stops at the
first point where it touches a closed blocked cell or the edge, a touched corner included; a
point on a blocked cell or its boundary reads 0 steps. The reading is the entry into what it
touches, by the traversal's expression for a face: ``(X - ox) / vx`` for the vertical line x =
X (as ``(ox - X) / -vx`` when vx < 0), ``(Y - oy) / vy`` for a horizontal one; where the ray
enters through a lattice corner, the larger of the two; where several cells are touched at the
same point, the least of their entries.

The walk visits the cells the ray passes in order, crossing one grid line at a time; which of
the next vertical and horizontal lines comes first is decided exactly (:func:`cross_sign`: the
float times where they differ by more than their rounding, else the sign of an exact sum of
products, error-free transformations of float64), so a ray through a lattice corner is seen to
pass it, and a ray beside one is not, whatever the rounding. Exact for coordinates and step
components above 1e-290 in magnitude (below that, the error-free products underflow).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gridnav.errors import ConfigError
from gridnav.portable import two_prod, two_sum
from gridnav.sensors import check_rays, ray_vectors


@njit(cache=True)
def _sum_sign(terms, e) -> int:
    """Sign of the exact sum of ``terms`` (float64; ``e``: scratch of the same length): Shewchuk's
    grow-expansion with zero elimination leaves a nonoverlapping expansion whose largest
    component has the sum's sign."""
    k = 0
    for i in range(terms.shape[0]):
        q = terms[i]
        m = 0
        for j in range(k):
            q, h = two_sum(q, e[j])
            if h != 0.0:
                e[m] = h
                m += 1
        if q != 0.0:
            e[m] = q
            m += 1
        k = m
    if k == 0:
        return 0
    return 1 if e[k - 1] > 0.0 else -1


@njit(cache=True)
def face_time(face, o, v):
    """Steps along a ray from coordinate ``o`` (component ``v`` != 0) to the grid line ``face``:
    ``(face - o) / v``, written ``(o - face) / -v`` when v < 0 (the same float)."""
    return (face - o) / v if v > 0.0 else (o - face) / -v


@njit(cache=True)
def _clear(tx, ty) -> int:
    """The sign of tx - ty where the float times decide it (each within 2.3e-16 of its exact
    value, relatively), else 2."""
    margin = 1e-15 * max(abs(tx), abs(ty))
    if tx - ty > margin:
        return 1
    if ty - tx > margin:
        return -1
    return 2


@njit(cache=True)
def _exact_cross(X, Y, ox, oy, vx, vy, scratch) -> int:
    """sign(vx vy) * sign((X - ox) vy - (Y - oy) vx), the products split error-free; ``scratch``:
    16 floats."""
    t = scratch[:8]
    t[0], t[1] = two_prod(X, vy)
    t[2], t[3] = two_prod(-ox, vy)
    t[4], t[5] = two_prod(-Y, vx)
    t[6], t[7] = two_prod(oy, vx)
    s = _sum_sign(t, scratch[8:])
    return s if (vx > 0.0) == (vy > 0.0) else -s


@njit(cache=True)
def cross_sign(X, Y, ox, oy, vx, vy) -> int:
    """The exact sign of ``(X - ox) / vx - (Y - oy) / vy``: which of the vertical line x = X and the
    horizontal line y = Y the ray from (ox, oy) along (vx, vy) crosses first (-1: x = X first, 0:
    both at once, through the lattice point (X, Y)). All finite; vx, vy != 0."""
    c = _clear(face_time(X, ox, vx), face_time(Y, oy, vy))
    return c if c != 2 else _exact_cross(X, Y, ox, oy, vx, vy, np.empty(16))


@njit(cache=True)
def _blocked(occ, x, y) -> bool:
    h, w = occ.shape
    return x < 0 or y < 0 or x >= w or y >= h or occ[y, x]


@njit(cache=True)
def on_blocked(occ, ox, oy) -> bool:
    """Whether (ox, oy), strictly inside the grid, lies in a closed blocked cell (inside one, or on
    its boundary)."""
    fx = math.floor(ox)
    fy = math.floor(oy)
    cx = int(fx)
    cy = int(fy)
    for x in (cx - 1, cx):
        if x < cx and ox != fx:
            continue
        for y in (cy - 1, cy):
            if y < cy and oy != fy:
                continue
            if 0 <= x < occ.shape[1] and 0 <= y < occ.shape[0] and occ[y, x]:
                return True
    return False


@njit(cache=True)
def _start(o, s):
    """The cell index the ray enters first along one axis (direction s = +-1) from coordinate o:
    floor(o), or o - 1 when o is on a grid line and the ray moves down it."""
    f = math.floor(o)
    return int(f) - 1 if (o == f and s < 0) else int(f)


@njit(cache=True)
def _axis_steps(occ, ox, oy, vx, vy) -> float:
    """Steps of an axis ray (one of vx, vy is 0): the cells of its column (row), and of the one beside
    it when the ray runs along a grid line."""
    along_y = vx == 0.0
    o, v, c = (oy, vy, ox) if along_y else (ox, vx, oy)
    s = 1 if v > 0.0 else -1
    k = _start(o, s)
    lane = int(math.floor(c))
    two = c == math.floor(c)  # on a grid line: the lanes either side both touch the ray
    line = float(k + 1) if s > 0 else float(k)
    while True:
        k += s
        if along_y:
            hit = _blocked(occ, lane, k) or (two and _blocked(occ, lane - 1, k))
        else:
            hit = _blocked(occ, k, lane) or (two and _blocked(occ, k, lane - 1))
        if hit:
            return face_time(line, o, v)
        line += s


@njit(cache=True)
def ray_steps(occ, ox, oy, vx, vy, scratch) -> float:
    """Steps along step vector (vx, vy) from (ox, oy), strictly inside the grid, to the first closed
    blocked cell or the edge the ray touches (0 from a point on a blocked cell); ``scratch``: 16
    floats for the exact comparison (:func:`cross_sign`)."""
    if on_blocked(occ, ox, oy):
        return 0.0
    if vx == 0.0 or vy == 0.0:
        return _axis_steps(occ, ox, oy, vx, vy)
    sx = 1 if vx > 0.0 else -1
    sy = 1 if vy > 0.0 else -1
    cx = _start(ox, sx)
    cy = _start(oy, sy)
    X = float(cx + 1) if sx > 0 else float(cx)  # the next vertical and horizontal lines
    Y = float(cy + 1) if sy > 0 else float(cy)
    tx = face_time(X, ox, vx)  # and the steps to them
    ty = face_time(Y, oy, vy)
    while True:
        c = _clear(tx, ty)
        if c == 2:
            c = _exact_cross(X, Y, ox, oy, vx, vy, scratch)
        if c < 0:
            cx += sx
            if _blocked(occ, cx, cy):
                return tx
            X += sx
            tx = face_time(X, ox, vx)
        elif c > 0:
            cy += sy
            if _blocked(occ, cx, cy):
                return ty
            Y += sy
            ty = face_time(Y, oy, vy)
        else:  # through the lattice point (X, Y): three cells touch it ahead
            a = _blocked(occ, cx + sx, cy)
            b = _blocked(occ, cx, cy + sy)
            d = _blocked(occ, cx + sx, cy + sy)
            if a or b or d:
                e = math.inf
                if a:
                    e = tx
                if b:
                    e = min(e, ty)
                if d:
                    e = min(e, max(tx, ty))
                return e
            cx += sx
            cy += sy
            X += sx
            Y += sy
            tx = face_time(X, ox, vx)
            ty = face_time(Y, oy, vy)


@njit(cache=True)
def cast_prepared(occ, world, origins, vec, out):
    """:func:`cast_rays_batch` without its checks, into ``out`` (N, len(vec)): for a caller
    whose arrays are already of the right shapes, dtypes and ranges (the batched vector envs),
    with ``vec`` = :func:`gridnav.sensors.ray_vectors` of its ray count."""
    scratch = np.empty(16)
    for k in range(origins.shape[0]):
        g = occ[world[k]]
        ox = origins[k, 0]
        oy = origins[k, 1]
        for j in range(vec.shape[0]):
            out[k, j] = ray_steps(g, ox, oy, vec[j, 0], vec[j, 1], scratch) - 0.5


def _origins(origins, h: int, w: int) -> np.ndarray:
    try:
        pts = np.ascontiguousarray(origins, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError("origins", type(origins).__name__, "an (N, 2) array of (x, y) world coordinates") from None
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ConfigError("origins", f"shape {pts.shape}", "an (N, 2) array of (x, y) world coordinates")
    bad = ~(np.isfinite(pts).all(axis=1) & (pts[:, 0] > 0) & (pts[:, 0] < w) & (pts[:, 1] > 0) & (pts[:, 1] < h))
    if bad.any():
        raise ConfigError("origins", tuple(pts[np.argmax(bad)].tolist()),
                          f"world coordinates strictly inside (0, {w}) x (0, {h})")
    return pts


def cast_rays_batch(occupancy, world, origins, rays: int = 8) -> np.ndarray:
    """(N, rays) float64 line readings of ``rays`` (8, 16 or 32) rays from each origin: origin k in
    world ``world[k]`` of ``occupancy`` ((B, H, W) bool, ``[b, y, x]``, True = blocked), at
    ``origins[k]`` ((N, 2) world units, strictly inside (0, W) x (0, H)). The readings of
    :meth:`physics.sensors.RangeSensors.read_sensors` for a line ray without noise or range."""
    n = check_rays(rays)
    try:
        occ = np.ascontiguousarray(occupancy, dtype=np.bool_)
    except (TypeError, ValueError):
        raise ConfigError("occupancy", type(occupancy).__name__, "a (B, H, W) boolean array") from None
    if occ.ndim != 3 or 0 in occ.shape:
        raise ConfigError("occupancy", f"an array of shape {occ.shape}", "a (B, H, W) boolean array")
    pts = _origins(origins, occ.shape[1], occ.shape[2])
    idx = np.asarray(world)
    if idx.shape != (pts.shape[0],) or not np.issubdtype(idx.dtype, np.integer) or idx.dtype == np.bool_:
        raise ConfigError("world", f"an array of shape {idx.shape} and dtype {idx.dtype}",
                          f"({pts.shape[0]},) integer indices into the {occ.shape[0]} worlds")
    if len(idx) and (idx.min() < 0 or idx.max() >= occ.shape[0]):
        raise ConfigError("world", int(idx.min() if idx.min() < 0 else idx.max()), f"indices in [0, {occ.shape[0]})")
    out = np.empty((pts.shape[0], n), dtype=np.float64)
    cast_prepared(occ, np.ascontiguousarray(idx, dtype=np.int64), pts, ray_vectors(n), out)
    return out


def cast_rays(occupancy, origins, rays: int = 8) -> np.ndarray:
    """(N, rays) float64 line readings from each of ``origins`` ((N, 2) world units) in one world,
    ``occupancy`` ((H, W) bool as :attr:`gridnav.GridWorld.occupancy`): :func:`cast_rays_batch`
    with one world."""
    try:
        occ = np.asarray(occupancy, dtype=np.bool_)
    except (TypeError, ValueError):
        raise ConfigError("occupancy", type(occupancy).__name__, "a 2-D boolean array indexed [y, x]") from None
    if occ.ndim != 2:
        raise ConfigError("occupancy", f"an array of shape {occ.shape}", "a 2-D boolean array indexed [y, x]")
    pts = np.asarray(origins)
    n = pts.shape[0] if pts.ndim == 2 else -1
    return cast_rays_batch(occ[None], np.zeros(max(n, 0), dtype=np.int64), origins, rays)
