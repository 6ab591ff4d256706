"""Robots wider than a cell: configuration-space inflation (gridnav.inflation) against a
brute-force disc check, and a disc of a real robot's radius driven by the expert through a
0.05 m ROS map in physics (real pymunk), never nearer the raw obstacles than its radius less
the collision slop."""

from __future__ import annotations

import json
import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

import physics  # noqa: F401  (registers the physics backend)
from gridnav.app.cli import main
from gridnav.errors import ConfigError
from gridnav.evaluate import EvalConfig, ExpertPolicy, eval_rng, run_episodes
from gridnav.inflation import MAX_RADIUS, InflatedWorld, inflate
from gridnav.maps import GridMap, MapSampler, load_map
from gridnav.world import GridWorld
from physics import PhysicsConfig, PhysicsWorld

ROS = Path(__file__).resolve().parent / "data" / "ros"
FLAT = ROS / "flat.yaml"


def _square_distance(px, py, ox, oy):
    """Distance from the point (px, py) to the unit square of cell (ox, oy)."""
    dx = max(ox - px, 0.0, px - (ox + 1))
    dy = max(oy - py, 0.0, py - (oy + 1))
    return math.hypot(dx, dy)


def _square_distance2(x, y, ox, oy):
    """The squared distance from cell (x, y)'s centre to cell (ox, oy)'s square, exactly."""
    c = Fraction(1, 2)
    dx = max(ox - (x + c), Fraction(0), (x + c) - (ox + 1))
    dy = max(oy - (y + c), Fraction(0), (y + c) - (oy + 1))
    return dx * dx + dy * dy


def _brute(occ, r):
    """A cell is blocked for the centre when it is blocked, or its centre lies strictly within r
    of a blocked cell's square or of a cell outside the grid (checked cell by cell)."""
    h, w = occ.shape
    out = occ.copy()
    k = int(math.ceil(r)) + 1
    for y in range(h):
        for x in range(w):
            for oy in range(y - k, y + k + 1):
                for ox in range(x - k, x + k + 1):
                    outside = not (0 <= ox < w and 0 <= oy < h)
                    if (outside or occ[oy, ox]) and _square_distance2(x, y, ox, oy) < Fraction(r) ** 2:
                        out[y, x] = True
    return out


@pytest.mark.parametrize("r", [0.0, 0.3, 0.5, 0.51, 1 / math.sqrt(2), 1.0, 1.5, math.hypot(1.5, 0.5), 2.1, 2.5, 4.2])
def test_inflate_matches_the_brute_force_disc_check(r):
    rng = np.random.default_rng(int(r * 1000))
    for _ in range(6):
        h, w = (int(v) for v in rng.integers(3, 19, 2))  # rectangular both ways
        occ = rng.random((h, w)) < rng.uniform(0.0, 0.25)
        got = inflate(occ, r)
        assert got.shape == occ.shape and got.dtype == np.bool_
        np.testing.assert_array_equal(got, _brute(occ, r), err_msg=f"{w} x {h}, r={r}")


def test_inflation_blocks_exactly_the_cells_a_disc_would_touch():
    occ = np.zeros((9, 11), dtype=bool)
    occ[4, 5] = True  # one obstacle in the middle
    # 1.2 cells: the 8 neighbours (0.5 and 0.707 away) and the 4 cells two steps away along
    # the axes (1.5) are not all inside; only distances below 1.2 are
    got = inflate(occ, 1.2)
    inner = got[1:-1, 1:-1]  # away from the edge
    assert inner.sum() == 9  # the obstacle and its 8 neighbours (distances 0.5, 0.707 < 1.2)
    assert got[4, 3] == False and got[6, 5] == False  # noqa: E712  (1.5 away)
    assert got[0].all() and got[-1].all() and got[:, 0].all() and got[:, -1].all()  # the edge is 0.5 away


def test_inflate_and_the_inflated_world_refuse_bad_arguments():
    occ = np.zeros((5, 6), dtype=bool)
    for bad in (-0.1, math.nan, math.inf, MAX_RADIUS + 1, "2", None, True):
        with pytest.raises(ConfigError):
            inflate(occ, bad)
    with pytest.raises(ConfigError):
        inflate(None, 1.0)
    with pytest.raises(ConfigError, match="obstacles"):
        InflatedWorld(occ, (1, 1), (4, 3), np.zeros((5, 7), dtype=bool), 0.3)
    with pytest.raises(ConfigError, match="start"):
        InflatedWorld.of(occ, (0, 0), (3, 2), 1.0)  # the corner is within 1 of the edge


def test_a_wide_disc_needs_an_inflated_world():
    occ = np.zeros((12, 12), dtype=bool)
    wide = PhysicsConfig(agent_radius=1.2)
    with pytest.raises(ConfigError, match="agent_radius"):
        PhysicsWorld(GridWorld(occ, (5, 5), (8, 8)), wide)
    with pytest.raises(ConfigError, match="agent_radius"):  # inflated, but by less than the radius
        PhysicsWorld(InflatedWorld.of(occ, (5, 5), (8, 8), 1.0), wide)
    world = InflatedWorld.of(occ, (5, 5), (8, 8), 1.2)
    pw = PhysicsWorld(world, wide)
    assert pw.agent_shape.radius == pytest.approx(1.2)
    # the body meets the raw grid (its four edges), not the inflated ring around it
    assert len(pw.obstacles) == 0 and len(pw.boundary) == 4


def _drawn_worlds(gmap, radius_cells, n):
    grid = inflate(gmap.occupancy, radius_cells)
    sampler = MapSampler(GridMap(grid, gmap.source, gmap.path, gmap.resolution, gmap.origin), "no-corner-cut")
    worlds = []
    for i in range(n):
        start, goal = sampler.draw(eval_rng(0, i))
        worlds.append(InflatedWorld(grid, start, goal, gmap.occupancy, radius_cells))
    return worlds


def _clearance(occ, points, reach):
    """The least distance from any of ``points`` to a blocked cell's square (or the outside)."""
    h, w = occ.shape
    best = math.inf
    for px, py in points:
        cx, cy = int(px), int(py)
        for oy in range(cy - reach, cy + reach + 1):
            for ox in range(cx - reach, cx + reach + 1):
                if not (0 <= ox < w and 0 <= oy < h) or occ[oy, ox]:
                    best = min(best, _square_distance(px, py, ox, oy))
    return best


@pytest.mark.parametrize("radius_m", [0.105, 0.3])
def test_a_real_robot_on_a_ros_map_reaches_every_goal_without_touching_the_raw_map(radius_m):
    gmap = load_map(FLAT)
    assert gmap.resolution == 0.05
    r = radius_m / gmap.resolution  # 2.1 and 6 cells
    worlds = _drawn_worlds(gmap, r, 100)
    config = EvalConfig(backend="physics", diagonal="no-corner-cut", options=PhysicsConfig(agent_radius=r),
                        trace=False)
    episodes = run_episodes(ExpertPolicy(), worlds, config)
    outcomes = [e.outcome for e in episodes]
    assert outcomes.count("collision") == 0
    assert outcomes.count("success") >= 98
    # the disc's centre over every sub-step of a few whole paths keeps its radius from the raw map
    traced = run_episodes(ExpertPolicy(), worlds[:8], EvalConfig(backend="physics", diagonal="no-corner-cut",
                                                                  options=PhysicsConfig(agent_radius=r)))
    reach = int(math.ceil(r)) + 1
    for e in traced:
        points = [p for step in e.trajectory for p in np.asarray(step).reshape(-1, 2)]
        assert len(points) > 10
        assert _clearance(gmap.occupancy, points, reach) >= r - config.options.slop


def test_the_physics_envs_refuse_a_disc_wider_than_their_raw_cells():
    import gymnasium as gym

    for env_id in ("gridnav/PhysicsNav-v0", "gridnav/PhysicsNavContinuous-v0"):
        with pytest.raises(ConfigError, match="agent_radius"):
            gym.make(env_id, physics={"agent_radius": 0.7})


@pytest.mark.parametrize("radius_m", ["0.105", "0.3"])
def test_evaluate_a_turtlebot_sized_disc_on_a_ros_map_in_physics(radius_m, tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = main(["evaluate", "--policy", "expert", "--map", str(FLAT), "--backend", "physics", "--agent-radius-m",
               radius_m, "--worlds", "100", "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    r = json.loads(out.read_text())
    assert r["episodes"] == 100 and r["agent_radius"] == pytest.approx(float(radius_m) / 0.05)
    assert r["success_rate"] >= 0.98 and r["collision_rate"] == 0.0
    assert "the map inflated by" in text and r["inflation_radius"] == pytest.approx(r["agent_radius"] + 0.02)


def test_scenarios_cut_off_by_the_inflation_are_counted_not_dropped(tmp_path, capsys):
    # office.yaml: 24 x 14 cells at 0.05 m; a 0.06 m disc (1.2 cells) blocks every cell beside a wall
    scen = tmp_path / "office.scen"
    scen.write_text("version 1\n"
                    "0\toffice.yaml\t24\t14\t2\t2\t5\t10\t9.0\n"     # open floor to open floor
                    "0\toffice.yaml\t24\t14\t1\t1\t5\t10\t10.0\n"    # a start beside two walls
                    "0\toffice.yaml\t24\t14\t3\t3\t20\t6\t20.0\n")   # through the door
    out = tmp_path / "r.json"
    for backend in ("grid", "physics"):
        rc = main(["evaluate", "--policy", "expert", "--map", str(ROS / "office.yaml"), "--scen", str(scen),
                   "--scen-any-map", "--backend", backend, "--agent-radius-m", "0.06", "--json", str(out)])
        text = capsys.readouterr().out
        assert rc == 0
        r = json.loads(out.read_text())
        assert r["episodes"] == 2 and r["unreachable_inflated"] == 1 and r["success_rate"] == 1.0, r
        assert "1 scenarios not run" in text
    rc = main(["evaluate", "--policy", "expert", "--map", str(ROS / "office.yaml"), "--scen", str(scen),
               "--scen-any-map", "--agent-radius-m", "0.5"])  # 10 cells: nothing is left
    assert rc == 2 and "once inflated by the agent's radius (10 cells)" in capsys.readouterr().err


def test_agent_radius_m_needs_a_map_with_a_resolution_and_a_bounded_radius(capsys):
    arena = Path(__file__).resolve().parent / "data" / "movingai" / "arena.map"
    for argv, want in (([str(arena), "--agent-radius-m", "0.2"], "without a resolution"),
                       ([str(FLAT), "--agent-radius-m", "3.3"], "must lie in"),
                       ([str(FLAT), "--agent-radius-m", "0.001", "--backend", "physics"], "above the collision slop")):
        rc = main(["evaluate", "--policy", "expert", "--map", *argv, "--worlds", "2"])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and want in err, err
