"""gridnav.paper_expert: the numba kernel against the literal reference of the paper's rules
(tests/paper_reference.py), optimality against scipy's Dijkstra, golden paths on hand-drawn maps."""

from dataclasses import replace

import numpy as np
import pytest

from gridnav import GridWorld, NoPathError, WorldConfig, generate_world
from gridnav.dataset import preset, rebuild_world
from gridnav.directions import rule_code
from gridnav.paper_expert import PaperWorkspace, paper_astar, paper_search
from gridnav_reference import check_path, cost_from, random_free_cell
from paper_reference import path_float_cost, paper_reference_path

# Golden maps. Moves below are gridnav's (north up). sqrt(2) sums, added from the start:
#   D+D+O = 0x1.ea09e667f3bcdp+1 > D+O+D = O+D+D = 0x1.ea09e667f3bccp+1   (O = 1, D = sqrt(2))
#   D+D+D+O = D+D+O+D = 0x1.4f876ccdf6cdap+2 > D+O+D+D = O+D+D+D = 0x1.4f876ccdf6cd9p+2
#   O+D = D+O, D+D (one addition, commutative: always bit-identical)
# In the paper's frame (y down) a more northern cell is lexicographically smaller, so a pure
# lexicographic rule goes NE as early as it can, and west before east.
GOLDEN = {
    # Only NE,NE,E and NE,E,NE are optimal ((1, 0) blocked). Lexicographic order alone would take
    # NE,NE,E; its float sum is one ulp larger, so the float-sum rule decides: NE,E,NE.
    "float-sum decides": ("""
        ...G
        ....
        S#..
        """, [(0, 0), (1, 1), (2, 1), (3, 2)]),
    # E,NE and NE,E have bit-identical sums: the lexicographic rule decides. The second cells
    # are (1, 0) and (1, 1), paper frame (1, 1) and (1, 0): (1, 1) in gridnav's frame is smaller.
    "lexicographic decides": ("""
        ..G
        S..
        """, [(0, 0), (1, 1), (2, 1)]),
    # Around a single obstacle, NW,NE against NE,NW (bit-identical sums): the west cell (1, 1)
    # has the smaller x, so the lexicographic rule goes west.
    "lexicographic goes west": ("""
        ..G..
        ..#..
        ..S..
        """, [(2, 0), (1, 1), (2, 2)]),
    # Both decide: of the four optimal orders of E,NE,NE,NE the float sum keeps NE,E,NE,NE and
    # E,NE,NE,NE (bit-identical), which the lexicographic rule separates: NE first. (The
    # lexicographic rule alone would take NE,NE,NE,E.)
    "float sum, then lexicographic": ("""
        ....G
        .....
        .....
        S....
        """, [(0, 0), (1, 1), (2, 1), (3, 2), (4, 3)]),
}


@pytest.mark.golden
@pytest.mark.parametrize("name", list(GOLDEN))
def test_golden_paths_on_hand_drawn_maps(name):
    text, expected = GOLDEN[name]
    w = GridWorld.from_ascii(text)
    path = paper_astar(w.occupancy, w.start, w.goal)
    assert path.dtype == np.int64 and path.shape == (len(expected), 2)
    assert [tuple(p) for p in path.tolist()] == expected
    assert paper_reference_path(w.occupancy, w.start, w.goal) == expected


@pytest.mark.golden
def test_golden_float_sums_are_as_the_comments_say():
    d, o = np.sqrt(2.0), 1.0
    ddo, dod, odd = (float(np.float64(a) + b + c) for a, b, c in ((d, d, o), (d, o, d), (o, d, d)))
    assert dod == odd < ddo
    assert ddo.hex() == "0x1.ea09e667f3bcdp+1"
    path = GOLDEN["float sum, then lexicographic"][1]
    assert path_float_cost(path).hex() == "0x1.4f876ccdf6cd9p+2"
    assert path_float_cost([(0, 0), (1, 1), (2, 2), (3, 3), (4, 3)]).hex() == "0x1.4f876ccdf6cdap+2"


def _worlds():
    """>= 500 worlds: paper-3k's own, walled ones, dense no-corner-cut ones with random ends."""
    out = []
    cfg = preset("paper-3k")
    out += [(rebuild_world(cfg, r), "free") for r in range(250)]
    walls = preset("paper-10k-3walls")
    out += [(rebuild_world(walls, r), "free") for r in range(150)]
    rng = np.random.default_rng(2024)
    for k in range(100):
        rule = "no-corner-cut" if k % 2 else "free"
        wc = WorldConfig(size=int(rng.integers(6, 16)), obstacle_prob=0.3, wall_count=2,
                         wall_max_len=5, min_start_goal_distance=3.0, diagonal=rule)
        out.append((generate_world(wc, rng), rule))
    for k in range(50):  # ends drawn anywhere, so some pairs are disconnected
        occ = rng.random((10, 10)) < 0.35
        s, g = random_free_cell(rng, occ), random_free_cell(rng, occ)
        out.append((GridWorld(occ, s, g), "free" if k % 2 else "no-corner-cut"))
    return out


WORLDS = _worlds()


def test_kernel_matches_the_reference_and_is_optimal_on_550_worlds():
    assert len(WORLDS) >= 500
    ws = {}  # one workspace per grid size, reused across worlds (as the dataset kernel will)
    unreachable = 0
    for w, rule in WORLDS:
        occ = np.ascontiguousarray(w.occupancy)
        arrays = ws.setdefault(occ.shape, PaperWorkspace(*occ.shape)).arrays()
        n = paper_search(occ, *w.start, *w.goal, rule_code(rule), *arrays)
        ref = paper_reference_path(occ, w.start, w.goal, rule)
        best = cost_from(occ, w.start, rule)[w.goal[1], w.goal[0]]
        if ref is None:
            assert n == -1 and not np.isfinite(best)
            unreachable += 1
            continue
        got = list(zip(arrays[-2][:n].tolist(), arrays[-1][:n].tolist()))
        assert got == ref, (w.start, w.goal, rule, str(w))
        assert abs(check_path(occ, got, w.start, w.goal, rule) - best) <= 1e-9
    assert unreachable > 0  # the disconnected branch was exercised


def test_surrounded_start_or_goal_has_no_path():
    # First map: every neighbour of S is blocked. Second: every neighbour of G is blocked
    # ((3, 0), (3, 1), (4, 1)). No rule can help either, so both rules must raise.
    for text in ("""
        .....
        .###.
        .#S#.
        .###.
        ....G
        """, """
        S....
        .....
        ...##
        ...#G
        """):
        w = GridWorld.from_ascii(text)
        for rule in ("free", "no-corner-cut"):
            assert paper_reference_path(w.occupancy, w.start, w.goal, rule) is None
            with pytest.raises(NoPathError):
                paper_astar(w.occupancy, w.start, w.goal, rule)


def test_squeeze_between_blocked_cells_depends_on_the_rule():
    w = GridWorld.from_ascii("""
        ....
        #G..
        S#..
        ....
        """)
    assert paper_astar(w.occupancy, w.start, w.goal).tolist() == [[0, 1], [1, 2]]
    # Without corner cuts the only way round is south, east twice, north twice, west.
    expected = [(0, 1), (0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2)]
    corner = paper_astar(w.occupancy, w.start, w.goal, "no-corner-cut")
    assert [tuple(c) for c in corner.tolist()] == expected
    assert paper_reference_path(w.occupancy, w.start, w.goal, "no-corner-cut") == expected


def test_start_equal_to_goal_and_bad_ends():
    occ = np.zeros((4, 4), dtype=bool)
    occ[2, 1] = True
    assert paper_astar(occ, (3, 0), (3, 0)).tolist() == [[3, 0]]
    with pytest.raises(ValueError, match="blocked"):
        paper_astar(occ, (1, 2), (3, 0))
    with pytest.raises(ValueError, match="outside"):
        paper_astar(occ, (0, 0), (4, 0))


def test_paths_differ_from_gridnavs_current_expert_somewhere():
    """The paper's rule is not gridnav's current tie-break (else issue 10 would be moot)."""
    from gridnav import astar

    cfg = replace(preset("paper-3k"), runs=40)
    differ = 0
    for r in range(cfg.runs):
        w = rebuild_world(cfg, r)
        differ += paper_astar(w.occupancy, w.start, w.goal).tolist() != [list(c) for c in astar(w.occupancy, w.start, w.goal)]
    assert differ > 0


def test_dataset_rows_are_the_reference_paths_rows():
    """The paper expert's dataset rows (paper-3k's first 300 runs) equal rows built from the
    literal reference's paths: cells, moves, sensors, goal features and optimal-move masks from
    independent implementations; every path optimal (scipy's Dijkstra)."""
    import math

    from gridnav.dataset import generate_dataset
    from gridnav_reference import MOVES, cost_to_go, optimal_mask_reference, ray_walk, reference_bearing

    cfg = replace(preset("paper-3k"), runs=300)
    assert cfg.expert == "paper"
    df = generate_dataset(cfg)
    want = []
    for r in range(cfg.runs):
        w = rebuild_world(cfg, r)
        path = paper_reference_path(w.occupancy, w.start, w.goal, "free")
        dist = cost_to_go(w.occupancy, w.goal, "free")
        assert abs(check_path(w.occupancy, path, w.start, w.goal, "free") - dist[w.start[1], w.start[0]]) <= 1e-9
        masks = optimal_mask_reference(w.occupancy, dist, "free")
        gx, gy = w.goal
        for (x, y), (x1, y1) in zip(path[:-1], path[1:]):
            want.append((r, x, y, *ray_walk(w.occupancy, x, y), math.hypot(gx - x, gy - y),
                         reference_bearing(gx - x, gy - y), MOVES.index((x1 - x, y1 - y)), int(masks[y, x])))
    cols = ["run_id", "position_x", "position_y", *[f"sensor_{i}" for i in range(8)], "distance_to_goal",
            "goal_direction", "action", "optimal_actions"]
    got = list(df[cols].itertuples(index=False, name=None))
    assert len(got) == len(want)
    for g, e in zip(got, want):
        assert g[:11] == e[:11] and g[13:] == e[13:], (g, e)
        assert abs(g[11] - e[11]) <= 1e-12 and abs(g[12] - e[12]) <= 1e-12
