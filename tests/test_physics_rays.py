"""Physics rays off cell centres: no ray reads through a blocked cell, anywhere.

Rays from points on lattice diagonals and anti-diagonals pass exactly through lattice corners;
pymunk decides such a touch from rounded arithmetic (physics/sensors.py). The sampled points
here sit on those diagonals (exactly: x - y or x + y is an integer, checked in rationals), off
cell centres by 1e-12 to 0.5 (0.5: exact lattice corners), or beside them by a hair (near
misses), plus constructed exact corner hits for the off-lattice rays of 16 and 32.

The check is independent of the code under test: each blocked cell (and a ring of cells
outside the grid, standing for the world's edge) is a closed unit square; the segment from the
origin along the ray's step vector (:func:`gridnav.sensors.ray_vectors`, the definition) is
cut against it by slabs, in rational arithmetic wherever the float slabs are within 1e-9 of a
decision (their own error is below 1e-13 for these sizes: at most two roundings of values
under 2^7). A ray's reading r implies the segment to T = r + 1/2 steps (exact rational of the
float). Two properties are asserted:

- no point strictly inside a blocked cell lies on the segment to T - 1e-9: the reading never
  passes through a blocked cell. The 1e-9 absorbs the rounding of the reading itself (the end
  of a correct reading lies within a few ulps, < 1e-13 steps, of the face it hit, either
  side); a ray that reads through a cell misses it by its whole chord.
- T equals the exact first touch of a closed blocked cell (or the edge) within 1e-9: a ray
  that touches a blocked cell's corner stops there (the sensor's corner rule), and no ray
  stops short. A point on a blocked cell's boundary touches it at distance 0.

The fast caster of physics/raycast.py is checked against the same reference, and against the
segment-query sensor bit for bit on >= 10^5 rays of each ray count (uniform points, points on
grid lines and lattice corners, cell centres, diagonal points, exact corner hits) in random
rectangular worlds.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

import physics
from gridnav import ConfigError, GridWorld, WorldConfig, generate_world
from gridnav.sensors import ray_vectors
from physics.raycast import cast_rays, cast_rays_batch
from physics.replay import path_actions

TOL = 1e-9
"""Steps: the float prefilter's margin and the allowance at the reading's end (module docstring)."""
GRID = 44
"""Sample offsets are multiples of 2^-GRID, so that x +- y of a point is exact (coordinates < 2^8)."""


# ----------------------------------------------------------------------------- the reference

def closed_cells(occ) -> np.ndarray:
    """(K, 2) float (x, y) of every blocked cell and of the ring of cells just outside the grid."""
    h, w = occ.shape
    ys, xs = np.nonzero(occ)
    ring = [(x, y) for x in range(-1, w + 1) for y in (-1, h)] + [(x, y) for x in (-1, w) for y in range(h)]
    return np.concatenate([np.stack([xs, ys], 1), np.array(ring)]).astype(np.float64)


def _slabs(cells, o, v, opened: bool):
    """Float (lo, hi) of the parameter interval in which o + s v lies in each cell's square, per
    axis; an axis the ray does not move along gives (-inf, inf) where o lies in the square's
    extent (open or closed) and (inf, -inf) where not."""
    out = []
    for a in (0, 1):
        c = cells[:, a]
        if v[a] == 0.0:
            inside = ((c < o[a]) & (o[a] < c + 1)) if opened else ((c <= o[a]) & (o[a] <= c + 1))
            out.append((np.where(inside, -np.inf, np.inf), np.where(inside, np.inf, -np.inf)))
        else:
            t1, t2 = (c - o[a]) / v[a], (c + 1 - o[a]) / v[a]
            out.append((np.minimum(t1, t2), np.maximum(t1, t2)))
    return out


def _exact_interval(cell, o, v, opened: bool):
    """Exact (lo, hi) of the parameter interval in which o + s v lies in the cell's square (for the
    open square: the open interval), +-inf where unbounded; None when an axis the ray does not
    move along misses the square."""
    lo, hi = -math.inf, math.inf
    for a in (0, 1):
        c = Fraction(cell[a])
        if v[a] == 0.0:
            if not ((c < o[a] < c + 1) if opened else (c <= o[a] <= c + 1)):
                return None
            continue
        t1, t2 = (c - Fraction(o[a])) / Fraction(v[a]), (c + 1 - Fraction(o[a])) / Fraction(v[a])
        lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
    return lo, hi


def first_touch(occ, o, v, cells=None) -> Fraction:
    """Exact steps along the ray to the first closed blocked cell (or the edge) it touches."""
    cells = closed_cells(occ) if cells is None else cells
    (lx, hx), (ly, hy) = _slabs(cells, o, v, opened=False)
    lo, hi = np.maximum(np.maximum(lx, ly), 0.0), np.minimum(hx, hy)
    sure = lo < hi - TOL
    bound = lo[sure].min() if sure.any() else np.inf  # no touch can come later than a sure one
    ts = []
    for k in np.nonzero((lo <= hi + TOL) & (lo <= bound + TOL))[0]:
        iv = _exact_interval(cells[k], o, v, opened=False)
        if iv is not None and iv[0] <= iv[1] and iv[1] >= 0:  # [lo, hi] meets s >= 0
            ts.append(max(iv[0], Fraction(0)))
    assert ts, "the reference found no cell: the ring of outside cells must stop every ray"
    return min(ts)


def passes_interior(occ, o, v, end: Fraction, cells=None) -> bool:
    """Whether a point strictly inside a blocked cell (or outside the grid) lies on the segment from
    o to o + end v (exact)."""
    if end < 0:
        return False
    cells = closed_cells(occ) if cells is None else cells
    (lx, hx), (ly, hy) = _slabs(cells, o, v, opened=True)
    lo, hi = np.maximum(np.maximum(lx, ly), 0.0), np.minimum(np.minimum(hx, hy), float(end))
    for k in np.nonzero(lo < hi + TOL)[0]:
        iv = _exact_interval(cells[k], o, v, opened=True)
        # the open interval (lo, hi) meets [0, end]
        if iv is not None and iv[0] < iv[1] and iv[1] > 0 and iv[0] < end:
            return True
    return False


def check_readings(occ, origins, readings, vectors):
    """(rays checked, list of failures) of readings (N, n) from origins (N, 2) against the reference."""
    cells = closed_cells(occ)
    failures = []
    for k, o in enumerate(origins.tolist()):
        for j, v in enumerate(vectors.tolist()):
            end = Fraction(float(readings[k, j])) + Fraction(1, 2)
            through = passes_interior(occ, o, v, end - Fraction(TOL), cells)
            exact = first_touch(occ, o, v, cells)
            if through or abs(end - exact) > TOL:
                failures.append((tuple(o), j, float(readings[k, j]), float(exact) - 0.5, through))
    return origins.shape[0] * vectors.shape[0], failures


# ----------------------------------------------------------------------------- sample points

def _grid(d: float) -> float:
    return math.ldexp(round(math.ldexp(d, GRID)), -GRID)


def _offset(rng) -> float:
    """A signed offset along a diagonal: 1e-12..0.2 (log-uniform), 0.2..0.5, exactly 0.5 (a lattice
    corner) or 0 (the centre)."""
    u = rng.random()
    if u < 0.6:
        d = 10.0 ** rng.uniform(-12.0, math.log10(0.2))
    elif u < 0.8:
        d = rng.uniform(0.2, 0.5)
    elif u < 0.95:
        d = 0.5
    else:
        d = 0.0
    return _grid(d) * (1.0 if rng.random() < 0.5 else -1.0)


def diagonal_points(occ, rng, count: int, near_miss: float = 0.1) -> np.ndarray:
    """(count, 2) points exactly on the lattice diagonal or anti-diagonal through a free cell's
    centre (a fraction ``near_miss`` of them moved off it by 2^-44 .. 1e-6: rays beside corners)."""
    h, w = occ.shape
    ys, xs = np.nonzero(~occ)
    out = []
    while len(out) < count:
        i = rng.integers(len(xs))
        cx, cy, d = int(xs[i]), int(ys[i]), _offset(rng)
        anti = rng.random() < 0.5
        x, y = cx + 0.5 + d, cy + 0.5 + (-d if anti else d)
        if rng.random() < near_miss:
            y += _grid(10.0 ** rng.uniform(-13.0, -6.0)) * (1.0 if rng.random() < 0.5 else -1.0) or math.ldexp(1, -GRID)
        elif anti:
            assert Fraction(x) + Fraction(y) == cx + cy + 1
        else:
            assert Fraction(x) - Fraction(y) == cx - cy
        if 0.0 < x < w and 0.0 < y < h:
            out.append((x, y))
    return np.array(out, dtype=np.float64)


def corner_hits(occ, n: int, rng, count: int) -> np.ndarray:
    """Up to ``count`` origins from which an off-lattice ray of n passes exactly through a corner of a
    blocked cell (or of the grid): corner - 2^k * v, kept where that is exact in rationals."""
    h, w = occ.shape
    vec = ray_vectors(n)
    ys, xs = np.nonzero(occ)
    corners = [(x + dx, y + dy) for x, y in zip(xs.tolist(), ys.tolist()) for dx in (0, 1) for dy in (0, 1)]
    corners += [(0, 0), (w, 0), (0, h), (w, h)]
    out = []
    for _ in range(40 * count):
        cx, cy = corners[rng.integers(len(corners))]
        j = int(rng.integers(n))
        if j % (n // 8) == 0:
            continue
        s = math.ldexp(1.0, int(rng.integers(-3, 5)))
        vx, vy = vec[j]
        x, y = cx - s * vx, cy - s * vy
        if not (0.0 < x < w and 0.0 < y < h):
            continue
        if Fraction(cx) - Fraction(x) == s * Fraction(vx) and Fraction(cy) - Fraction(y) == s * Fraction(vy):
            out.append((x, y))
            if len(out) == count:
                break
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def random_worlds(rng, count: int, size: int = 20):
    cfg = WorldConfig(size=size, obstacle_prob=0.2, wall_count=2, min_start_goal_distance=4.0)
    return [generate_world(cfg, rng) for _ in range(count)]


# ----------------------------------------------------------------------------- the sensor

def test_the_reference_on_hand_worked_rays():
    """The reference itself: a touched corner stops the ray, a missed corner does not, a point on a
    blocked cell's edge touches it at 0."""
    occ = np.zeros((12, 12), dtype=bool)
    occ[7, 7] = True
    sw = (-1.0, -1.0)
    assert first_touch(occ, (9.3, 9.3), sw) == Fraction(9.3) - 8  # enters (7, 7) through its corner (8, 8)
    assert passes_interior(occ, (9.3, 9.3), sw, Fraction(3))
    assert not passes_interior(occ, (9.3, 9.3), sw, Fraction(9.3) - 8)
    occ[7, 7], occ[8, 7] = False, True  # (7, 8): its south-east corner (8, 8) is on the ray
    assert first_touch(occ, (9.3, 9.3), sw) == Fraction(9.3) - 8
    assert not passes_interior(occ, (9.3, 9.3), sw, Fraction(9.3))  # touches, never enters, on to the corner (0, 0)
    assert first_touch(occ, (9.3, 9.25), sw) == Fraction(9.25)  # passes below that corner: on to the edge y = 0
    assert not passes_interior(occ, (9.3, 9.25), sw, Fraction(9.25))
    assert passes_interior(occ, (9.3, 9.25), sw, Fraction(9.25) + Fraction(1, 10**6))  # past the edge
    assert first_touch(occ, (8.0, 8.5), (0.0, 1.0)) == 0  # on the east edge of (7, 8)
    assert first_touch(occ, (8.5, 8.0), (1.0, 0.0)) == Fraction(3.5)  # along the line y = 8, to the edge
    assert first_touch(occ, (9.5, 8.0), (-1.0, 0.0)) == Fraction(1.5)  # along y = 8 onto (7, 8)'s corner
    assert not passes_interior(occ, (9.5, 8.0), (-1.0, 0.0), Fraction(9.5))  # slides along its south face


def test_hand_worked_diagonal_rays():
    """The brief's example and its neighbours: from (9.3, 9.3) the SW ray enters blocked (7, 7)
    through its corner after 1.3 steps; a blocked side cell whose corner it touches stops it
    there too, one it passes beside by 0.05 does not; a point on a blocked cell's corner reads 0
    on every ray; a ray along a grid line stops at a corner on it."""
    occ = np.zeros((12, 12), dtype=bool)
    occ[7, 7] = True
    pw = physics.PhysicsWorld(GridWorld(occ, (1, 1), (10, 1)))
    r = pw.read_sensors([(9.3, 9.3), (9.3, 9.25), (8.0, 8.0), (9.0, 9.0), (9.5, 8.0)])
    assert r[0, 5] == pytest.approx(0.8, abs=1e-12)  # the corner (8, 8)
    assert r[1, 5] == pytest.approx(0.8, abs=1e-12)  # the east face, at (8, 7.95)
    assert r[2].tolist() == [-0.5] * 8  # on the corner of (7, 7)
    assert r[3].tolist() == [2.5, 2.5, 2.5, 2.5, 8.5, 0.5, 8.5, 2.5]
    assert r[4, 6] == pytest.approx(1.0, abs=1e-12)  # W along y = 8 onto the corner (8, 8)
    occ[7, 7], occ[8, 7] = False, True
    pw = physics.PhysicsWorld(GridWorld(occ, (1, 1), (10, 1)))
    r = pw.read_sensors([(9.3, 9.3), (9.3, 9.25)])
    assert r[0, 5] == pytest.approx(0.8, abs=1e-12)  # grazes the corner (8, 8) of (7, 8)
    assert r[1, 5] == pytest.approx(8.75, abs=1e-12)  # passes below it: on to the edge


@pytest.mark.parametrize("n", [8, 16, 32])
def test_no_ray_reads_through_a_blocked_cell(n):
    """>= 10^4 rays of n from points on lattice diagonals (and beside them), exact corner hits for
    the off-lattice rays: every reading stops at the exact first touch, never inside a cell."""
    rng = np.random.default_rng(1000 + n)
    vectors = ray_vectors(n)
    total, failures, hits = 0, [], 0
    for w in random_worlds(rng, 20):
        pts = diagonal_points(w.occupancy, rng, 10_000 // (20 * n) + 1)
        if n > 8:
            extra = corner_hits(w.occupancy, n, rng, 8)
            hits += len(extra)
            pts = np.concatenate([pts, extra])
        pw = physics.PhysicsWorld(w, rays=n)
        readings = pw.read_sensors(pts)
        rays = pw.sensor_rays(pts, exact=True)
        assert np.array_equal(rays.readings, readings) and np.array_equal(rays.exact, readings)
        k, bad = check_readings(w.occupancy, pts, readings, vectors)
        total += k
        failures += bad
    assert total >= 10_000 and (n == 8 or hits >= 100)
    assert failures == [], f"{len(failures)} of {total} rays wrong, e.g. {failures[:3]}"


def test_rays_beside_a_corner_by_a_hair():
    """Long rays passing a blocked cell's corner at 1e-12 .. 1e-4 to either side (and through it),
    in a 64 x 64 world: where pymunk's vertex test is noise (a few 1e-8 of the distance), the
    exact path decides."""
    occ = np.zeros((64, 64), dtype=bool)
    occ[40, 39] = True  # its south-east corner is (40, 40)
    occ[20, 20] = True  # its south-west corner is (20, 20)
    origins = []
    for s, t in ((0.75, 0.75), (5.5, 5.5), (17.25, 12.25), (23.0, 19.5)):
        for e in [0.0] + [sign * 10.0 ** k for k in np.arange(-12.0, -3.5, 0.5) for sign in (1.0, -1.0)]:
            e = _grid(e)  # SW rays beside (40, 40), SE rays beside (20, 20): e > 0 passes outside, e < 0 enters
            origins += [(40.0 + s + e, 40.0 + s - e), (20.0 - t - e, 20.0 + t - e)]
    origins = np.array(origins)
    for n in (8, 16):
        readings = physics.PhysicsWorld(GridWorld(occ, (0, 0), (1, 0)), rays=n).read_sensors(origins)
        k, bad = check_readings(occ, origins, readings, ray_vectors(n))
        assert k >= 2000 and bad == [], f"{len(bad)} of {k} wrong, e.g. {bad[:3]}"


def test_thick_and_noisy_rays_off_centres():
    """ray_radius > 0 (pymunk's swept circle) and sensor noise still work from diagonal points: the
    circle stops no later than the line (its exact reading, the line sensor's), the noise is
    the generator's, around the line readings."""
    rng = np.random.default_rng(5)
    w = random_worlds(rng, 1)[0]
    pts = diagonal_points(w.occupancy, rng, 300)
    line = physics.PhysicsWorld(w).read_sensors(pts)
    thick = physics.PhysicsWorld(w, physics.PhysicsConfig(ray_radius=0.2)).sensor_rays(pts, exact=True)
    assert np.array_equal(thick.exact, line)
    assert np.all(thick.readings <= line + 1e-9) and np.all(thick.readings >= -0.5)
    assert (thick.readings < line - 0.01).mean() > 0.5  # the circle touches earlier
    cfg = physics.PhysicsConfig(sensor_noise_std=0.05)
    a = physics.PhysicsWorld(w, cfg, rng=np.random.default_rng(9)).sensor_rays(pts)
    b = physics.PhysicsWorld(w, cfg, rng=np.random.default_rng(9)).read_sensors(pts)
    assert np.array_equal(a.readings, b) and np.array_equal(a.noiseless, line)
    err = (b - line)[line > 0.5] * np.tile(physics.PhysicsWorld(w).sensors._step, (len(pts), 1))[line > 0.5]
    assert abs(err.mean()) < 0.01 and 0.04 < err.std() < 0.06


def test_agent_rays_after_expert_moves():
    """The rollout's call (the agent's centre, wherever the physics left it) after every move of
    the expert's paths, diagonal moves included."""
    rng = np.random.default_rng(7)
    vectors = ray_vectors(8)
    total, failures = 0, []
    for w in random_worlds(rng, 30):
        pw = physics.PhysicsWorld(w)
        replay = physics.expert_replay(pw)
        if replay.path is None:
            continue
        pw.reset(replay.path[0])
        for a in path_actions(replay.path):
            pw.step(a)
            p = np.array([pw.position])
            k, bad = check_readings(w.occupancy, p, pw.read_sensors(), vectors)
            total += k
            failures += bad
    assert total >= 8 * 300
    assert failures == [], f"{len(failures)} of {total} rays wrong, e.g. {failures[:3]}"


# ----------------------------------------------------------------------------- the fast caster

def random_grid(rng) -> GridWorld:
    """A rectangular world of 2..30 x 2..30 cells, 0..45% blocked (two free cells kept)."""
    h, w = (int(v) for v in rng.integers(2, 31, size=2))
    occ = rng.random((h, w)) < rng.uniform(0.0, 0.45)
    occ.flat[:2] = False
    return GridWorld(occ, (0, 0), (1 % w, 1 // w))


def mixed_points(occ, rng, n: int, count: int) -> np.ndarray:
    """Uniform points (some inside blocked cells), points on grid lines and on lattice corners,
    cell centres, points on lattice diagonals (exact, and beside them), exact corner hits."""
    h, w = occ.shape
    q = count // 8
    uni = rng.uniform((0, 0), (w, h), size=(3 * q, 2))
    line = rng.uniform((0, 0), (w, h), size=(q, 2))
    axis = rng.integers(0, 2, size=q)
    line[np.arange(q), axis] = np.ceil(line[np.arange(q), axis])
    corners = np.stack([rng.integers(1, max(w, 2), size=q), rng.integers(1, max(h, 2), size=q)], 1).astype(float)
    centres = np.stack([rng.integers(0, w, size=q), rng.integers(0, h, size=q)], 1) + 0.5
    parts = [uni, line, corners, centres]
    if (~occ).sum() and min(h, w) > 1:
        parts.append(diagonal_points(occ, rng, 2 * q))
    if n > 8 and occ.any():
        parts.append(corner_hits(occ, n, rng, q))
    pts = np.concatenate(parts)
    keep = (pts[:, 0] > 0) & (pts[:, 0] < w) & (pts[:, 1] > 0) & (pts[:, 1] < h)
    return pts[keep]


@pytest.mark.parametrize("n", [8, 16, 32])
def test_fast_caster_equals_the_segment_query_sensor(n):
    """>= 10^5 rays of n: cast_rays gives the segment-query sensor's readings, bit for bit."""
    rng = np.random.default_rng(2000 + n)
    total = 0
    worst = 0.0
    while total < 100_000:
        w = random_grid(rng)
        pts = mixed_points(w.occupancy, rng, n, 2400 // n)
        fast = cast_rays(w.occupancy, pts, n)
        seg = physics.PhysicsWorld(w, rays=n).read_sensors(pts)
        worst = max(worst, float(np.abs(fast - seg).max(initial=0.0)))
        assert np.array_equal(fast, seg), (w.occupancy.shape, pts[np.nonzero((fast != seg).any(1))[0][:3]])
        total += fast.size
    assert worst <= 1e-9  # (equal bit for bit, above)


@pytest.mark.parametrize("n", [8, 16, 32])
def test_fast_caster_against_the_reference(n):
    """The caster alone, against the rational reference, where the sensor is hardest."""
    rng = np.random.default_rng(3000 + n)
    total, failures = 0, []
    for w in random_worlds(rng, 6, size=12):
        pts = diagonal_points(w.occupancy, rng, 200 // n + 10)
        if n > 8:
            pts = np.concatenate([pts, corner_hits(w.occupancy, n, rng, 40)])
        k, bad = check_readings(w.occupancy, pts, cast_rays(w.occupancy, pts, n), ray_vectors(n))
        total += k
        failures += bad
    assert total >= 1500 and failures == [], failures[:3]


def test_batch_caster_is_the_per_world_caster():
    rng = np.random.default_rng(11)
    worlds = random_worlds(rng, 5, size=14)
    occ = np.stack([w.occupancy for w in worlds])
    idx = rng.integers(0, 5, size=600)
    pts = np.concatenate([mixed_points(worlds[i].occupancy, rng, 16, 16)[:1] for i in idx])
    for n in (8, 16, 32):
        out = cast_rays_batch(occ, idx, pts, n)
        assert out.shape == (600, n) and out.dtype == np.float64
        for i in range(5):
            sel = idx == i
            assert np.array_equal(out[sel], cast_rays(occ[i], pts[sel], n))
    assert cast_rays_batch(occ, idx[:0], pts[:0], 8).shape == (0, 8)


def test_caster_bad_input():
    occ = np.zeros((4, 5), dtype=bool)
    for bad in ([(0.0, 1.0)], [(5.0, 1.0)], [(1.0, 4.0)], [(np.nan, 1.0)], np.zeros((2, 3)), "points"):
        with pytest.raises(ConfigError, match="^origins: "):
            cast_rays(occ, bad)
    with pytest.raises(ConfigError, match="^rays: "):
        cast_rays(occ, [(1.0, 1.0)], 12)
    with pytest.raises(ConfigError, match="^occupancy: "):
        cast_rays(np.zeros(5, dtype=bool), [(1.0, 1.0)])
    with pytest.raises(ConfigError, match="^occupancy: "):
        cast_rays_batch(occ, [0], [(1.0, 1.0)])
    for idx in ([1], [-1], [0, 0], [0.0], [True]):
        with pytest.raises(ConfigError, match="^world: "):
            cast_rays_batch(occ[None], np.array(idx), [(1.0, 1.0)])
    assert cast_rays(occ, [(2.5, 1.5)]).tolist() == [[2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 2.0, 2.0]]
