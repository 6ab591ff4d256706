"""gridnav.sensors: exact readings on hand-built worlds, a brute-force ray walk, goal features."""

import math

import numpy as np
import pytest

from gridnav import GridWorld, grid_sensors
from gridnav.sensors import distance_to_goal, goal_direction
from gridnav_reference import random_occupancy, ray_walk

# North at the top: the first line is y = 4, the last y = 0; x grows to the right.
MAP = """
#.....G
..#....
...S.#.
.#.....
....#..
"""

# (x, y) -> readings in the order N, NE, E, SE, S, SW, W, NW, worked out by hand from MAP.
EXPECTED = {
    (3, 2): [2, 2, 1, 2, 2, 2, 3, 0],  # interior: every direction ends differently
    (0, 0): [3, 0, 3, 0, 0, 0, 0, 0],  # SW corner: NE neighbour blocked, edges elsewhere
    (6, 4): [0, 0, 0, 0, 4, 4, 5, 0],  # NE corner (the goal cell)
    (6, 0): [4, 0, 0, 0, 0, 0, 1, 4],  # SE corner
    (0, 3): [0, 1, 1, 3, 3, 0, 0, 0],  # west edge, N neighbour blocked
    (2, 0): [2, 4, 1, 0, 0, 0, 2, 0],  # south edge, long NE diagonal to the far corner
    (5, 3): [1, 1, 1, 1, 0, 3, 2, 1],  # blocked cell just south, top and east edges one away
}


@pytest.fixture(scope="module")
def world():
    return GridWorld.from_ascii(MAP)


def test_map_parsed_north_up(world):
    occ = world.occupancy
    assert occ.shape == (5, 7)
    assert world.start == (3, 2) and world.goal == (6, 4)
    assert sorted(map(tuple, np.argwhere(occ)[:, ::-1].tolist())) == [(0, 4), (1, 1), (2, 3), (4, 0), (5, 2)]


@pytest.mark.parametrize("cell", sorted(EXPECTED))
def test_exact_readings(world, cell):
    got = grid_sensors(world.occupancy, np.array([cell]))
    assert got.shape == (1, 8)
    assert got.dtype == np.int64
    assert got[0].tolist() == EXPECTED[cell]


def test_exact_readings_batched_in_order(world):
    cells = sorted(EXPECTED)
    got = grid_sensors(world.occupancy, np.array(cells))
    assert got.tolist() == [EXPECTED[c] for c in cells]


def test_single_position_shape_2_accepted(world):
    assert grid_sensors(world.occupancy, np.array([3, 2])).tolist() == [EXPECTED[(3, 2)]]


def test_boxed_in_cell_reads_zero_except_open_diagonal():
    w = GridWorld.from_ascii("""
        ###
        #S#
        ##G
    """)
    assert grid_sensors(w.occupancy, np.array([[1, 1]])).tolist() == [[0, 0, 0, 1, 0, 0, 0, 0]]
    # The goal cell in the SE corner: only its NW neighbour (the start) is free, then a wall.
    assert grid_sensors(w.occupancy, np.array([[2, 0]])).tolist() == [[0, 0, 0, 0, 0, 0, 0, 1]]


def test_open_non_square_grid_counts_to_the_edges():
    # 6 wide, 3 tall: a transposed [x, y] indexing would read past or short of the edges.
    w, h = 6, 3
    occ = np.zeros((h, w), dtype=bool)
    cells = np.array([(x, y) for y in range(h) for x in range(w)])
    got = grid_sensors(occ, cells)
    for (x, y), row in zip(cells.tolist(), got.tolist()):
        n, e, s, wst = h - 1 - y, w - 1 - x, y, x
        assert row == [n, min(n, e), e, min(s, e), s, min(s, wst), wst, min(n, wst)], (x, y)


def test_brute_force_ray_walk_on_random_positions():
    rng = np.random.default_rng(20240601)
    checked = 0
    for k in range(40):
        size = int(rng.integers(2, 31))
        occ = random_occupancy(rng, size, float(rng.choice([0.0, 0.05, 0.1, 0.3, 0.6])))
        # Blocked cells too: a sensor at a blocked cell still counts the free cells beyond it.
        pos = rng.integers(0, size, size=(40, 2))
        got = grid_sensors(occ, pos)
        want = [ray_walk(occ, int(x), int(y)) for x, y in pos]
        assert got.tolist() == want
        checked += len(pos)
    assert checked >= 1000


def test_brute_force_every_cell_non_square():
    rng = np.random.default_rng(7)
    occ = rng.random((9, 23)) < 0.2
    cells = np.array([(x, y) for y in range(9) for x in range(23)])
    assert grid_sensors(occ, cells).tolist() == [ray_walk(occ, x, y) for x, y in cells.tolist()]


def test_integer_occupancy_same_as_bool():
    rng = np.random.default_rng(3)
    occ = rng.random((12, 12)) < 0.25
    pos = rng.integers(0, 12, size=(50, 2))
    assert np.array_equal(grid_sensors(occ.astype(np.int8), pos), grid_sensors(occ, pos))


def test_empty_positions():
    out = grid_sensors(np.zeros((4, 4), bool), np.zeros((0, 2), dtype=np.int64))
    assert out.shape == (0, 8)


@pytest.mark.parametrize("bad", [[[4, 0]], [[0, 4]], [[-1, 0]], [[0, -1]]])
def test_positions_outside_rejected(bad):
    with pytest.raises(ValueError, match="inside"):
        grid_sensors(np.zeros((4, 4), bool), np.array(bad))


def test_float_or_misshaped_positions_rejected():
    with pytest.raises(ValueError, match="integer"):
        grid_sensors(np.zeros((4, 4), bool), np.array([[1.0, 2.0]]))
    with pytest.raises(ValueError, match="shape"):
        grid_sensors(np.zeros((4, 4), bool), np.array([[1, 2, 3]]))


# ----------------------------------------------------------------------------- goal features

def test_distance_to_goal_exact():
    pos = np.array([[0, 0], [3, 4], [5, 5], [2, 7]])
    got = distance_to_goal(pos, (3, 4))
    assert got.dtype == np.float64
    assert got.tolist() == [5.0, 0.0, math.sqrt(5.0), math.sqrt(10.0)]


@pytest.mark.parametrize("offset, angle", [
    ((0, 1), 0.0), ((1, 1), math.pi / 4), ((1, 0), math.pi / 2), ((1, -1), 3 * math.pi / 4),
    ((0, -1), math.pi), ((-1, -1), 5 * math.pi / 4), ((-1, 0), 3 * math.pi / 2),
    ((-1, 1), 7 * math.pi / 4), ((0, 5), 0.0), ((2, 1), math.atan2(2, 1)),
    ((-3, 4), 2 * math.pi - math.atan2(3, 4)),
])
def test_goal_direction_clockwise_from_north(offset, angle):
    # The goal lies at ``offset`` (dx east, dy north) from the agent.
    agent = np.array([[10, 10]])
    goal = (10 + offset[0], 10 + offset[1])
    got = goal_direction(agent, goal)
    assert got[0] == pytest.approx(angle, abs=1e-12)


def test_goal_direction_matches_direction_index_and_range():
    # Direction i's bearing is i * 45 degrees, the same order as sensors and actions.
    from gridnav.directions import DX, DY

    for i in range(8):
        got = goal_direction(np.array([[5, 5]]), (5 + 3 * int(DX[i]), 5 + 3 * int(DY[i])))
        assert got[0] == pytest.approx(i * math.pi / 4, abs=1e-12)
    rng = np.random.default_rng(11)
    pos = rng.integers(0, 50, size=(2000, 2))
    got = goal_direction(pos, (25, 25))
    assert np.all(got >= 0.0) and np.all(got < 2 * math.pi)
    # Just west of due north must be close to 2*pi, never wrapped to a negative angle.
    near = goal_direction(np.array([[1, 0]]), (0, 10**6))
    assert 2 * math.pi - 1e-5 < near[0] < 2 * math.pi
