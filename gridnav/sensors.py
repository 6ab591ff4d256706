"""Grid range sensors and goal features, vectorised over many positions.

The robot has ``n`` rays, ``n`` in :data:`RAYS` (8, the paper's, by default; 16 or 32 for richer
sensors). Ray ``j`` points at the bearing ``j * 2*pi/n`` clockwise from north
(:func:`ray_angles`), so ray ``j * n/8`` is direction ``j`` of :mod:`gridnav.directions`
(for n = 16 ray 2i is direction i, for n = 32 ray 4i).

The reading of a ray from a cell centre is ``d / L - 1/2``: ``d`` the distance (world units)
from the centre along the ray to the first blocked cell it enters (or the world's edge), ``L =
1 / max(|sin|, |cos|)`` of the ray's bearing (its length per column or row crossed; the step
vectors of :func:`ray_vectors` have that length).

- The 8 lattice directions read the integer count of free cells from the agent's cell along
  the direction before the first blocked cell or the edge (0 when the neighbouring cell is
  blocked or outside): the paper's definition, ``d = (k + 1/2) L``. A diagonal ray at the corner
  between two blocked side cells goes on (it "enters" only the diagonal cell; the ``free``
  rule's corner semantics), so for n = 8 nothing changed from the 8-ray sensor.
- Every other ray (n = 16, 32): from a cell centre it never passes exactly through a lattice
  corner (the tangent of k * 11.25 degrees is irrational off the lattice angles), so the first
  blocked cell entered is well defined; an exact grid traversal (Amanatides-Woo) finds it, and
  the reading is non-integer in general (float64). It is at least 0 and at most the largest
  reading along the dominant axis to the edge.

Distances are in cells, angles in radians.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .directions import DX, DY
from .errors import ConfigError
from .portable import TAN_SIXTEENTHS, bearings, norm
from .validate import check_choice, check_grid

_DX = DX.copy()
_DY = DY.copy()

RAYS: tuple[int, ...] = (8, 16, 32)
"""The ray counts a world, dataset, evaluation or environment may use (8: the paper's)."""


def check_rays(value) -> int:
    """``value`` as one of :data:`RAYS` (ConfigError naming the field ``rays`` otherwise)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError("rays", value, "one of " + ", ".join(map(str, RAYS)))
    return int(check_choice("rays", int(value), RAYS))


def ray_angles(n: int = 8) -> np.ndarray:
    """(n,) bearings of the n rays, radians clockwise from north: ray j at j * 2*pi/n."""
    n = check_rays(n)
    return np.arange(n) * (2.0 * math.pi / n)


def ray_vectors(n: int = 8) -> np.ndarray:
    """(n, 2) step vectors (x east, y north) of the n rays: the ray's direction scaled so that
    its larger component has magnitude 1 (length L = 1 / max(|sin|, |cos|), world units). The
    smaller component is the tangent of the ray's angle from the nearest axis, a multiple of
    pi/16, from the correctly rounded :data:`gridnav.portable.TAN_SIXTEENTHS` (the same bits on
    every machine); the 8 lattice rays get the exact (dx, dy) of :mod:`gridnav.directions`."""
    n = check_rays(n)
    t = TAN_SIXTEENTHS
    v = np.empty((n, 2))
    for j in range(n):
        octant, o = divmod(j * (32 // n), 4)  # the bearing is (4 octant + o) * pi/16
        a, b = t[o], t[4 - o]  # tan of the angle past the octant's start, and before its end
        v[j] = ((a, 1), (1, b), (1, -a), (b, -1), (-a, -1), (-1, -b), (-1, a), (-b, 1))[octant]
    lattice = np.arange(0, n, n // 8)
    v[lattice, 0] = DX
    v[lattice, 1] = DY
    return np.ascontiguousarray(v)


def step_lengths(n: int = 8) -> np.ndarray:
    """(n,) L of each ray: 1 on the axes, sqrt(2) on the diagonals (world units per step)."""
    v = ray_vectors(n)
    return norm(v[:, 0], v[:, 1])


def sensor_columns(n: int = 8) -> list[str]:
    """The dataset / observation columns of n rays: sensor_0 .. sensor_{n-1}."""
    return [f"sensor_{j}" for j in range(check_rays(n))]


def lattice_rays(n: int = 8) -> np.ndarray:
    """(8,) the index of the ray of direction i (0..7) among n rays: i * n / 8."""
    return np.arange(8) * (check_rays(n) // 8)


def table_rays(table) -> int:
    """The ray count of a DataFrame or dict of columns: how many of sensor_0, sensor_1, ... it
    holds in a row from 0 (ConfigError when that is not one of :data:`RAYS`)."""
    n = 0
    while f"sensor_{n}" in table:
        n += 1
    return check_rays(n)


def lattice_readings(table) -> np.ndarray:
    """(N, 8) float64: the 8 lattice-direction readings of an n-ray table or observation (ray
    i * n/8 is direction i), for the code that thinks in the 8 moves (maps, Bug2, the GRU)."""
    idx = lattice_rays(table_rays(table))
    return np.column_stack([np.asarray(table[f"sensor_{j}"], dtype=np.float64) for j in idx])


@njit(cache=True)
def ray_counts(occ, xs, ys, out):
    """Fill ``out[k, i]`` with the free-cell count from (xs[k], ys[k]) along direction i."""
    h, w = occ.shape
    for k in range(xs.shape[0]):
        x0 = xs[k]
        y0 = ys[k]
        for i in range(8):
            dx = _DX[i]
            dy = _DY[i]
            x = x0 + dx
            y = y0 + dy
            n = 0
            while 0 <= x < w and 0 <= y < h and not occ[y, x]:
                n += 1
                x += dx
                y += dy
            out[k, i] = n


@njit(cache=True)
def ray_readings(occ, xs, ys, vx, vy, out):
    """Fill ``out[k, j]`` (float64) with the reading of ray j (step vector (vx[j], vy[j]), of
    :func:`ray_vectors`) from the centre of cell (xs[k], ys[k]): lattice rays by counting cells
    (bit-equal to :func:`ray_counts`), the others by an exact grid traversal."""
    h, w = occ.shape
    for k in range(xs.shape[0]):
        x0 = xs[k]
        y0 = ys[k]
        for j in range(vx.shape[0]):
            ax = abs(vx[j])
            ay = abs(vy[j])
            if (ax == 0.0 or ax == 1.0) and (ay == 0.0 or ay == 1.0):  # a lattice direction
                dx = int(vx[j])
                dy = int(vy[j])
                x = x0 + dx
                y = y0 + dy
                n = 0
                while 0 <= x < w and 0 <= y < h and not occ[y, x]:
                    n += 1
                    x += dx
                    y += dy
                out[k, j] = n
                continue
            sx = 1 if vx[j] > 0 else -1
            sy = 1 if vy[j] > 0 else -1
            # steps (units of L) to the kx-th vertical / ky-th horizontal cell boundary: (k + 1/2) / |v|
            kx = 0
            ky = 0
            x = x0
            y = y0
            while True:
                tx = (kx + 0.5) / ax
                ty = (ky + 0.5) / ay
                if tx < ty:
                    x += sx
                    kx += 1
                    t = tx
                else:
                    y += sy
                    ky += 1
                    t = ty
                if not (0 <= x < w and 0 <= y < h) or occ[y, x]:
                    out[k, j] = t - 0.5
                    break


def _as_positions(positions) -> np.ndarray:
    try:
        pos = np.asarray(positions)
    except (TypeError, ValueError):
        raise ConfigError("positions", type(positions).__name__, "an (N, 2) array of (x, y) cells") from None
    if pos.ndim == 1 and pos.shape == (2,):
        pos = pos[None, :]
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ConfigError("positions", f"an array of shape {pos.shape}", "an (N, 2) array of (x, y) cells")
    if not np.issubdtype(pos.dtype, np.integer):
        raise ConfigError("positions", f"an array of dtype {pos.dtype}", "integer (x, y) cells")
    return pos.astype(np.int64, copy=False)


def grid_sensors(occupancy: np.ndarray, positions, rays: int = 8) -> np.ndarray:
    """The ``rays`` grid sensor readings at each (x, y) cell of ``positions`` -> (N, rays):
    int64 free-cell counts for 8 rays, float64 readings (module docstring) for 16 or 32.

    ``occupancy`` is indexed ``[y, x]`` (True = blocked); positions must lie inside it.
    """
    rays = check_rays(rays)
    occ = check_grid("occupancy", occupancy)
    pos = _as_positions(positions)
    h, w = occ.shape
    if len(pos) and (pos.min() < 0 or pos[:, 0].max() >= w or pos[:, 1].max() >= h):
        raise ConfigError("positions", "a cell outside the grid", f"cells inside the {w}x{h} grid")
    xs, ys = np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1])
    if rays == 8:
        out = np.empty((len(pos), 8), dtype=np.int64)
        ray_counts(occ, xs, ys, out)
        return out
    v = ray_vectors(rays)
    out = np.empty((len(pos), rays), dtype=np.float64)
    ray_readings(occ, xs, ys, np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1]), out)
    return out


def goal_features(x, y, goal_x, goal_y) -> tuple[np.ndarray, np.ndarray]:
    """The goal features of agents on cells (x, y) with goals on cells (goal_x, goal_y) (arrays
    or scalars, broadcast): (distance_to_goal, goal_direction), both float64. The distance is
    Euclidean between cell centres, in cells; the direction the bearing to the goal in radians
    clockwise from north, in [0, 2*pi). The one place these features are computed: datasets,
    DAgger labels and live observations all call it. Both are computed with correctly rounded
    operations only (:mod:`gridnav.portable`), so they are the same bits on every machine."""
    dx = np.asarray(goal_x, dtype=np.float64) - np.asarray(x, dtype=np.float64)
    dy = np.asarray(goal_y, dtype=np.float64) - np.asarray(y, dtype=np.float64)
    return norm(dx, dy), bearings(dx, dy)


def distance_to_goal(positions, goal) -> np.ndarray:
    """Euclidean distance between cell centres, in cells -> (N,) float64."""
    pos = _as_positions(positions)
    return goal_features(pos[:, 0], pos[:, 1], goal[0], goal[1])[0]


def goal_direction(positions, goal) -> np.ndarray:
    """Bearing from each position to the goal, radians clockwise from north, in [0, 2*pi)."""
    pos = _as_positions(positions)
    return goal_features(pos[:, 0], pos[:, 1], goal[0], goal[1])[1]


def bearing(dx, dy) -> np.ndarray:
    """Clockwise-from-north angle of the vector (dx, dy), in [0, 2*pi) (0 for (0, 0)):
    :func:`gridnav.portable.bearings`, bit-identical on every machine."""
    return bearings(dx, dy)
