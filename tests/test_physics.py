"""physics.PhysicsWorld: configuration, geometry, exact sensors, the corner degeneracy.

The dynamic body, its moves and the continuous command are in tests/test_physics_dynamics.py.

Expected values come from hand-built ASCII worlds or from independent models written here (a
corner walk for the sensors, segment-to-box distances for the trajectories), never from the
code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pytest

from gridnav import ConfigError, GridWorld, MapError, grid_sensors
from gridnav.backend import Backend
from gridnav.directions import DX, DY, IS_DIAGONAL, STEP_LENGTH
from physics import PhysicsConfig, PhysicsWorld, expert_replay, merged_rectangles, replay_path
from physics.geometry import AGENT_CATEGORY, SENSOR_FILTER
from worlds import free_cells, random_world

SQRT2 = math.sqrt(2.0)

# Centre (3, 3); every ray stops at a known cell and no ray passes a blocked cell's corner first.
#   N: (3,4) (3,5) free, (3,6) blocked -> 2      NE: (4,4) (5,5) (6,6), edge -> 3
#   E: (4,3) free, (5,3) blocked -> 1            SE: (4,2) free, (5,1) blocked -> 1
#   S: (3,2) (3,1) (3,0), edge -> 3              SW: (2,2) (1,1) (0,0), edge -> 3
#   W: (2,3) (1,3) free, (0,3) blocked -> 2      NW: (2,4) (1,5) (0,6), edge -> 3
CLEAN = """
...#...
.......
.......
#..S.#.
.......
.....#.
......G
"""
CLEAN_FREE = [2, 3, 1, 1, 3, 3, 2, 3]

# A squeeze world: the free path goes E, NE (between (1,1) blocked and (2,0) free), N.
SQUEEZE = """
..G
##.
S..
"""


def corner_model(occ, x, y, i) -> int:
    """Independent model of the line sensor at the centre of (x, y): the ray stops at the first
    lattice point it passes (after k + 0.5 steps) that touches a blocked cell or the outside.
    Axis rays touch only the cell ahead; diagonal rays touch the next diagonal cell and both
    off-diagonal cells sharing that corner."""
    h, w = occ.shape
    dx, dy = int(DX[i]), int(DY[i])

    def blocked(cx, cy):
        return not (0 <= cx < w and 0 <= cy < h) or bool(occ[cy, cx])

    k = 0
    while True:
        nx, ny = x + (k + 1) * dx, y + (k + 1) * dy
        if blocked(nx, ny) or (dx and dy and (blocked(nx, ny - dy) or blocked(nx - dx, ny))):
            return k
        k += 1


# ----------------------------------------------------------------------------- config

@pytest.mark.parametrize("field, value", [
    ("agent_radius", 0.0), ("agent_radius", -0.1), ("agent_radius", 64.5), ("agent_radius", 1e9),
    ("agent_radius", float("nan")), ("agent_radius", "0.3"), ("agent_radius", True),
    ("dt", 0.0), ("dt", -1.0), ("substeps", 0), ("substeps", 1.5), ("substeps", True),
    ("sensor_noise_std", -0.01), ("max_speed", 0.0), ("max_speed", 100.0), ("max_speed", 3.01),
    ("step_timeout", 0.0), ("slop", -1e-9), ("slop", 0.0), ("slop", 0.3), ("sensor_range", 0.0),
    ("ray_radius", -0.1), ("ray_radius", 0.3), ("mass", 0.0), ("mass", -1.0), ("friction", -0.1),
    ("elasticity", 1.5), ("elasticity", -0.1), ("max_accel", 0.0), ("settle_tolerance", 0.0),
    ("settle_tolerance", 0.5), ("settle_speed", 0.0), ("speed_noise_std", -0.1), ("heading_noise_std", -0.1),
    ("substeps", 0.5),
])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ConfigError) as exc:
        PhysicsConfig(**{field: value})
    assert exc.value.field == field
    assert str(exc.value).startswith(f"{field}: ")
    assert "\n" not in str(exc.value)


def test_config_defaults_and_fastest():
    c = PhysicsConfig()
    assert (c.agent_radius, c.ray_radius, c.sensor_noise_std, c.sensor_range) == (0.3, 0.0, 0.0, None)
    assert (c.speed_noise_std, c.heading_noise_std, c.actuation_noise) == (0.0, 0.0, False)
    assert c.substep_travel <= c.slop < c.agent_radius  # one pymunk step's travel bounds an impact's overlap
    assert c.max_force == c.mass * c.max_accel
    f = PhysicsConfig.fastest(slop=0.01)
    assert f.substep_travel == pytest.approx(f.slop, rel=1e-12) and f.max_speed == pytest.approx(1.0)
    assert PhysicsConfig.from_dict(c.to_dict()) == c


def test_bad_world_config_and_rng():
    w = GridWorld.from_ascii(CLEAN)
    with pytest.raises(ConfigError, match="^world: "):
        PhysicsWorld(w.occupancy)
    with pytest.raises(ConfigError, match="^config: "):
        PhysicsWorld(w, {"agent_radius": 0.3})
    with pytest.raises(ConfigError, match="^rng: "):
        PhysicsWorld(w, PhysicsConfig(sensor_noise_std=0.1))
    with pytest.raises(ConfigError, match="^rng: "):
        PhysicsWorld(w, rng=np.random.RandomState(0))
    with pytest.raises(ConfigError, match="^actuation_rng: "):
        PhysicsWorld(w, PhysicsConfig(heading_noise_std=0.1), rng=np.random.default_rng(0))
    with pytest.raises(ConfigError, match="^actuation_rng: "):
        PhysicsWorld(w, actuation_rng=np.random.RandomState(0))


@pytest.mark.parametrize("text, what", [
    ("S..\n..\n..G", "ragged"), ("S.x\n...\n..G", "unknown character"),
    ("...\n...\n..G", "S"), ("S..\n...\n...", "G"),
])
def test_bad_ascii_map(text, what):
    with pytest.raises(MapError, match=what):
        GridWorld.from_ascii(text)


def test_unknown_diagonal_rule():
    pw = PhysicsWorld(GridWorld.from_ascii(SQUEEZE))
    with pytest.raises(ConfigError, match="^diagonal: "):
        expert_replay(pw, "diagonal")
    with pytest.raises(ConfigError, match="^diagonal: "):
        replay_path(pw, [(0, 0), (1, 0)], rule="no-corner")


# ----------------------------------------------------------------------------- geometry

def test_space_layout():
    w = GridWorld.from_ascii(CLEAN)
    pw = PhysicsWorld(w)
    assert isinstance(pw, Backend)
    assert pw.world is w
    static = pw.space.static_body
    assert all(s.body is static for s in pw.obstacles + pw.boundary)
    assert len(pw.boundary) == 4 and all(isinstance(s, pymunk.Segment) for s in pw.boundary)
    assert sum(s.area for s in pw.obstacles) == pytest.approx(w.occupancy.sum())
    assert pw.agent_body.body_type == pymunk.Body.DYNAMIC and pw.control_body.body_type == pymunk.Body.KINEMATIC
    assert pw.agent_shape.radius == 0.3
    assert pw.agent_shape.filter.categories == AGENT_CATEGORY
    assert SENSOR_FILTER.mask & AGENT_CATEGORY == 0
    assert set(pw.space.shapes) == set(pw.obstacles + pw.boundary + (pw.agent_shape,))
    # the sensors skip the agent: a ray from outside straight through it hits the wall behind
    pw.reset((3, 3))
    hit = pw.space.segment_query_first((1.5, 3.5), (6.0, 3.5), 0.0, SENSOR_FILTER)
    assert hit is not None and hit.shape in pw.obstacles and hit.point.x == pytest.approx(5.0)
    hit = pw.space.segment_query_first((1.5, 3.5), (6.0, 3.5), 0.0, pymunk.ShapeFilter())
    assert hit.shape is pw.agent_shape and hit.point.x == pytest.approx(3.2)


def test_merged_rectangles_cover_exactly_the_blocked_cells():
    rng = np.random.default_rng(7)
    for _ in range(50):
        occ = rng.random((int(rng.integers(1, 12)), int(rng.integers(1, 12)))) < rng.uniform(0, 0.8)
        cover = np.zeros(occ.shape, dtype=int)
        for x0, y0, x1, y1 in merged_rectangles(occ):
            cover[y0:y1, x0:x1] += 1
        assert np.array_equal(cover, occ.astype(int))  # disjoint, and exactly the blocked cells
    assert merged_rectangles(np.array([[1, 1, 0], [1, 1, 0], [0, 1, 1]], bool)) == [(0, 0, 2, 2), (1, 2, 3, 3)]


def test_point_queries_see_the_grid():
    rng = np.random.default_rng(3)
    for _ in range(4):
        w = random_world(rng)
        pw = PhysicsWorld(w)
        h, wd = w.occupancy.shape
        for y in range(h):
            for x in range(wd):
                hits = pw.space.point_query((x + 0.5, y + 0.5), 0.0, SENSOR_FILTER)
                assert bool(hits) == bool(w.occupancy[y, x])


# ----------------------------------------------------------------------------- sensors

def test_exact_distances_on_a_clean_world():
    pw = PhysicsWorld(GridWorld.from_ascii(CLEAN))
    rays = pw.sensor_rays([(3.5, 3.5)], exact=True)
    free = np.array(CLEAN_FREE, dtype=float)
    assert rays.readings[0].tolist() == CLEAN_FREE
    expected = [(f + 0.5) * (SQRT2 if IS_DIAGONAL[i] else 1.0) for i, f in enumerate(CLEAN_FREE)]
    assert rays.distances[0].tolist() == expected  # exact: axis free + 0.5, diagonal (free + 0.5) * sqrt(2)
    assert rays.exact[0].tolist() == CLEAN_FREE
    assert rays.hit.all()
    ends = np.array([3.5, 3.5]) + (free + 0.5)[:, None] * np.stack([DX, DY], 1)
    assert np.array_equal(rays.hit_points[0], ends)
    assert pw.read_sensors().tolist() == [CLEAN_FREE]  # default: the agent's centre (the start)
    assert np.array_equal(pw.read_sensors(np.array([[3.5, 3.5]])), grid_sensors(pw.world.occupancy, [(3, 3)]))


def test_corner_graze_is_a_hit():
    w = GridWorld.from_ascii(SQUEEZE)
    pw = PhysicsWorld(w)
    # (1, 0): NE passes the corner (2, 1) of blocked (1, 1) -> 0 where the grid sees (2, 1) free
    r = pw.read_sensors([(1.5, 0.5), (2.5, 1.5)])
    g = grid_sensors(w.occupancy, [(1, 0), (2, 1)])
    assert g.tolist() == [[0, 1, 1, 0, 0, 0, 1, 0], [1, 0, 0, 0, 1, 1, 0, 1]]
    assert r.tolist() == [[0, 0, 1, 0, 0, 0, 1, 0], [1, 0, 0, 0, 1, 0, 0, 0]]
    d = pw.sensor_rays([(1.5, 0.5)]).distances[0]
    assert d[1] == 0.5 * SQRT2


@pytest.mark.parametrize("n_worlds, seed", [pytest.param(60, 11, id="60-worlds"),
                                            pytest.param(500, 12, id="500-worlds", marks=pytest.mark.slow)])
def test_centre_readings_match_the_grid_except_corner_grazes(n_worlds, seed):
    """Axis rays equal the grid everywhere; diagonal rays differ exactly where the independent
    corner walk stops before the grid's first blocked cell, and then read what it says."""
    rng = np.random.default_rng(seed)
    differing = predicted = rays_total = 0
    for _ in range(n_worlds):
        w = random_world(rng)
        occ = w.occupancy
        cells = free_cells(w)
        r = PhysicsWorld(w).read_sensors(cells + 0.5)
        g = grid_sensors(occ, cells).astype(float)
        model = np.array([[corner_model(occ, x, y, i) for i in range(8)] for x, y in cells], dtype=float)
        assert np.array_equal(r[:, ~IS_DIAGONAL], g[:, ~IS_DIAGONAL])
        assert np.array_equal(r, model)
        assert np.array_equal(r != g, model < g)
        differing += int((r != g).sum())
        predicted += int((model < g).sum())
        rays_total += r.size
    assert differing == predicted > 0
    assert rays_total > 8 * 10 * n_worlds


def test_sensor_range_thickness_and_points():
    w = GridWorld.from_ascii(CLEAN)
    pw = PhysicsWorld(w, PhysicsConfig(sensor_range=2.0))
    rays = pw.sensor_rays([(3.5, 3.5)], exact=True)
    # S (distance 3.5) and the long diagonals (3.5 * sqrt 2) are cut at range 2.0
    limit = [2.0 / s - 0.5 for s in STEP_LENGTH]
    assert rays.readings[0].tolist() == [min(f, lim) for f, lim in zip(CLEAN_FREE, limit)]
    assert rays.hit[0].tolist() == [f + 0.5 <= lim + 0.5 for f, lim in zip(CLEAN_FREE, limit)]
    assert rays.exact[0].tolist() == CLEAN_FREE

    thick = PhysicsWorld(w, PhysicsConfig(ray_radius=0.2)).sensor_rays([(3.5, 3.5)], exact=True)
    # E: the circle of 0.2 touches the face x = 5 when its centre is at x = 4.8
    assert thick.readings[0, 2] == pytest.approx(0.8, abs=1e-12)
    # S: it touches the south edge when its centre is 0.2 above it: distance 3.3, reading 2.8
    assert thick.readings[0, 4] == pytest.approx(2.8, abs=1e-12)
    assert np.all(thick.readings <= thick.exact)

    assert pw.read_sensors([(5.5, 3.5)]).tolist() == [[-0.5] * 8]  # inside a blocked cell
    for bad in ([(-0.1, 1.0)], [(1.0, 7.5)], [(0.0, 1.0)], [(1.0, 7.0)], [(np.nan, 1.0)], np.zeros((2, 3))):
        with pytest.raises(ConfigError, match="^points: "):
            pw.read_sensors(bad)


def test_noise_from_an_explicit_generator():
    w = GridWorld.from_ascii(CLEAN)
    cfg = PhysicsConfig(sensor_noise_std=0.05)
    pts = free_cells(w) + 0.5
    a = PhysicsWorld(w, cfg, rng=np.random.default_rng(5)).read_sensors(pts)
    b = PhysicsWorld(w, cfg, rng=np.random.default_rng(5)).read_sensors(pts)
    c = PhysicsWorld(w, cfg, rng=np.random.default_rng(6)).read_sensors(pts)
    clean = PhysicsWorld(w).read_sensors(pts)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.all(a >= -0.5)
    err = (a - clean) * STEP_LENGTH  # the noise is on the distance, in world units
    assert abs(err.mean()) < 0.02 and 0.03 < err.std() < 0.07
    pw = PhysicsWorld(w, cfg, rng=np.random.default_rng(5))
    assert np.array_equal(pw.read_sensors(pts, rng=np.random.default_rng(6)), c)  # per-call override
