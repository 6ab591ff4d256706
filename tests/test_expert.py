"""gridnav.expert: A* against scipy's Dijkstra, path legality, the distance field, optimal moves."""

import math

import numpy as np
import pytest

from gridnav import GridWorld, NoPathError, astar
from gridnav.expert import astar_with_cost, distance_field, mask_to_actions, optimal_moves
from gridnav_reference import (
    check_path, cost_to_go, legal_masks, move_legal, optimal_mask_reference, random_free_cell,
    random_occupancy,
)

RULES = ("free", "no-corner-cut")
S2 = math.sqrt(2.0)

# S (0, 1) and G (1, 2) touch diagonally between the blocked cells (1, 1) and (0, 2).
SQUEEZE = """
....
#G..
S#..
....
"""

# A diagonal line of blocked cells from (0, 3) to (3, 0): `free` slips through it, the
# corner-cut rule cannot.
DIAGONAL_WALL = """
#..G
.#..
..#.
S..#
"""

# A full-height wall: no path under either rule.
SPLIT = """
..#..
S.#.G
..#..
"""


def test_reference_vectorised_legality_matches_plain_rule():
    rng = np.random.default_rng(99)
    for _ in range(5):
        occ = random_occupancy(rng, 9, 0.3)
        for rule in RULES:
            masks = legal_masks(occ, rule)
            for y in range(9):
                for x in range(9):
                    for i in range(8):
                        assert masks[i][y, x] == (not occ[y, x] and move_legal(occ, x, y, i, rule))


# ----------------------------------------------------------------------------- hand-built maps

def test_squeeze_free_goes_diagonally_between_blocked_cells():
    w = GridWorld.from_ascii(SQUEEZE)
    path, cost = astar_with_cost(w.occupancy, w.start, w.goal, "free")
    assert path == [(0, 1), (1, 2)]
    assert cost == pytest.approx(S2, abs=1e-12)


def test_squeeze_no_corner_cut_goes_round():
    w = GridWorld.from_ascii(SQUEEZE)
    path, cost = astar_with_cost(w.occupancy, w.start, w.goal, "no-corner-cut")
    # The only move out of S is south; then east along the bottom and up the third column.
    assert path == [(0, 1), (0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2)]
    assert cost == pytest.approx(6.0, abs=1e-12)
    d = distance_field(w.occupancy, w.goal, "no-corner-cut")
    assert d[1, 0] == pytest.approx(6.0, abs=1e-12)
    assert d[2, 1] == 0.0
    assert distance_field(w.occupancy, w.goal, "free")[1, 0] == pytest.approx(S2, abs=1e-12)


def test_diagonal_wall_free_only():
    w = GridWorld.from_ascii(DIAGONAL_WALL)
    path, cost = astar_with_cost(w.occupancy, w.start, w.goal, "free")
    assert path == [(0, 0), (1, 1), (2, 2), (3, 3)]
    assert cost == pytest.approx(3 * S2, abs=1e-12)
    with pytest.raises(NoPathError, match="no-corner-cut"):
        astar(w.occupancy, w.start, w.goal, "no-corner-cut")
    d = distance_field(w.occupancy, w.goal, "no-corner-cut")
    assert np.isinf(d[0, 0]) and d[3, 3] == 0.0
    assert optimal_moves(w.occupancy, w.goal, "no-corner-cut")[0, 0] == 0
    assert optimal_moves(w.occupancy, w.goal, "free")[0, 0] == 1 << 1  # NE only


@pytest.mark.parametrize("rule", RULES)
def test_disconnected_map_raises_no_path(rule):
    w = GridWorld.from_ascii(SPLIT)
    with pytest.raises(NoPathError) as info:
        astar(w.occupancy, w.start, w.goal, rule)
    assert "(0, 1)" in str(info.value) and "(4, 1)" in str(info.value)
    d = distance_field(w.occupancy, w.goal, rule)
    assert np.isinf(d[:, :2]).all() and np.isfinite(d[:, 3:]).all()
    assert (optimal_moves(w.occupancy, w.goal, rule)[:, :2] == 0).all()


def test_start_equals_goal():
    occ = np.zeros((3, 3), bool)
    path, cost = astar_with_cost(occ, (1, 1), (1, 1))
    assert path == [(1, 1)] and cost == 0.0


@pytest.mark.parametrize("start, goal, what", [
    ((1, 1), (0, 0), "start"), ((0, 0), (1, 1), "goal"), ((5, 0), (0, 0), "start"), ((0, 0), (0, -1), "goal"),
])
def test_blocked_or_outside_endpoints_rejected(start, goal, what):
    occ = np.zeros((3, 3), bool)
    occ[1, 1] = True
    with pytest.raises(ValueError, match=what):
        astar(occ, start, goal)


def test_unknown_rule_rejected():
    from gridnav.errors import ConfigError

    with pytest.raises(ConfigError, match="diagonal"):
        astar(np.zeros((3, 3), bool), (0, 0), (2, 2), "diagonal")


@pytest.mark.parametrize("rule", RULES)
def test_open_grid_distance_is_octile(rule):
    h, w, goal = 5, 8, (5, 1)
    d = distance_field(np.zeros((h, w), bool), goal, rule)
    for y in range(h):
        for x in range(w):
            a, b = abs(x - goal[0]), abs(y - goal[1])
            assert d[y, x] == pytest.approx(max(a, b) - min(a, b) + S2 * min(a, b), abs=1e-12)


def test_open_grid_optimal_moves_exact():
    goal = (5, 5)
    m = optimal_moves(np.zeros((11, 11), bool), goal)
    assert m.dtype == np.uint8
    assert m[5, 5] == 0                                  # the goal
    assert mask_to_actions(int(m[5, 2])) == [2]           # due west: E only
    assert mask_to_actions(int(m[4, 2])) == [1, 2]        # (-3, -1): NE or E
    assert mask_to_actions(int(m[3, 3])) == [1]           # (-2, -2): NE only
    assert mask_to_actions(int(m[8, 5])) == [4]           # due north: S only
    assert mask_to_actions(int(m[9, 8])) == [4, 5]        # (+3, +4): S or SW
    assert mask_to_actions(int(m[6, 6])) == [5]           # (+1, +1): SW only


def test_astar_deterministic_and_layout_independent():
    rng = np.random.default_rng(5)
    for _ in range(20):
        occ = random_occupancy(rng, 15, 0.15)
        s, g = random_free_cell(rng, occ), random_free_cell(rng, occ)
        for rule in RULES:
            try:
                p1 = astar(occ, s, g, rule)
            except NoPathError:
                continue
            assert astar(occ.copy(), s, g, rule) == p1
            assert astar(np.asfortranarray(occ), s, g, rule) == p1
            assert astar(occ.astype(np.uint8), s, g, rule) == p1


# ----------------------------------------------------------------------------- against scipy

def _random_case(rng):
    while True:
        size = int(rng.integers(2, 26))
        occ = random_occupancy(rng, size, float(rng.uniform(0.0, 0.45)))
        if (~occ).sum() >= 2:
            break
    start = random_free_cell(rng, occ)
    goal = random_free_cell(rng, occ)
    return occ, start, goal


@pytest.mark.parametrize("rule", RULES)
def test_astar_cost_equals_scipy_dijkstra_on_random_worlds(rule):
    rng = np.random.default_rng(20240602 + RULES.index(rule))
    reachable = unreachable = 0
    for _ in range(600):
        occ, start, goal = _random_case(rng)
        ref = cost_to_go(occ, goal, rule)
        want = ref[start[1], start[0]]
        if not np.isfinite(want):
            with pytest.raises(NoPathError):
                astar_with_cost(occ, start, goal, rule)
            unreachable += 1
            continue
        path, cost = astar_with_cost(occ, start, goal, rule)
        assert abs(cost - want) <= 1e-9, (start, goal, cost, want)
        assert abs(check_path(occ, path, start, goal, rule) - cost) <= 1e-9
        assert len(set(path)) == len(path)  # an optimal path never revisits a cell
        assert astar(occ, start, goal, rule) == path
        reachable += 1
    assert reachable >= 500 and unreachable >= 10


@pytest.mark.parametrize("rule", RULES)
def test_distance_field_and_optimal_moves_equal_scipy(rule):
    rng = np.random.default_rng(77 + RULES.index(rule))
    for _ in range(500):
        occ, _, goal = _random_case(rng)
        ref = cost_to_go(occ, goal, rule)
        got = distance_field(occ, goal, rule)
        assert got.shape == occ.shape and got.dtype == np.float64
        assert np.array_equal(np.isinf(got), np.isinf(ref))
        fin = np.isfinite(ref)
        assert np.all(np.abs(got[fin] - ref[fin]) <= 1e-9)
        want = optimal_mask_reference(occ, ref, rule)
        moves = optimal_moves(occ, goal, rule)
        assert moves.dtype == np.uint8
        assert np.array_equal(moves.astype(np.int64), want)
        assert np.array_equal(optimal_moves(occ, goal, rule, dist=got), moves)
        # Every free cell that reaches the goal (other than the goal) has at least one optimal move.
        need = fin & ~occ
        need[goal[1], goal[0]] = False
        assert np.all(want[need] != 0)


@pytest.mark.parametrize("rule", RULES)
def test_astar_first_move_is_an_optimal_move(rule):
    rng = np.random.default_rng(31 + RULES.index(rule))
    n = 0
    for _ in range(200):
        occ, start, goal = _random_case(rng)
        if start == goal:
            continue
        try:
            path = astar(occ, start, goal, rule)
        except NoPathError:
            continue
        masks = optimal_moves(occ, goal, rule)
        for (x0, y0), (x1, y1) in zip(path[:-1], path[1:]):
            from gridnav.directions import from_delta

            assert masks[y0, x0] >> from_delta(x1 - x0, y1 - y0) & 1
        n += 1
    assert n >= 100


def test_rules_differ_on_random_worlds():
    # Sanity of the two references: no-corner-cut is never cheaper, and sometimes dearer.
    rng = np.random.default_rng(8)
    dearer = 0
    for _ in range(100):
        occ, _, goal = _random_case(rng)
        f = cost_to_go(occ, goal, "free")
        c = cost_to_go(occ, goal, "no-corner-cut")
        fin = np.isfinite(c)
        assert np.all(np.isfinite(f[fin]))
        assert np.all(c[fin] >= f[fin] - 1e-9)
        dearer += int(np.any(c[fin] > f[fin] + 1e-9) or np.any(np.isfinite(f) & ~fin))
    assert dearer >= 20
