"""gridnav.world: WorldConfig validation, ASCII maps, and the generator's guarantees."""

import math

import numpy as np
import pytest

from gridnav import ConfigError, GridWorld, WorldConfig, WorldGenerationError, generate_world
from gridnav.errors import MapError
from gridnav_reference import cost_to_go

S2 = math.sqrt(2.0)


# ----------------------------------------------------------------------------- WorldConfig

def test_defaults_match_the_issue():
    c = WorldConfig()
    assert (c.size, c.obstacle_prob, c.wall_count, c.wall_min_len, c.wall_max_len,
            c.min_start_goal_distance, c.diagonal) == (20, 0.1, 0, 3, 10, 8.0, "free")
    assert c.max_attempts >= 1


def test_config_dict_round_trip():
    c = WorldConfig(size=13, obstacle_prob=0.25, wall_count=2, wall_min_len=2, wall_max_len=5,
                    min_start_goal_distance=4.5, diagonal="no-corner-cut", max_attempts=7)
    assert WorldConfig.from_dict(c.to_dict()) == c


@pytest.mark.parametrize("field, value", [
    ("size", 1), ("size", 0), ("size", -5), ("size", 2.5), ("size", "20"), ("size", True), ("size", None),
    ("obstacle_prob", -0.01), ("obstacle_prob", 1.01), ("obstacle_prob", float("nan")),
    ("obstacle_prob", "0.1"), ("obstacle_prob", None),
    ("wall_count", -1), ("wall_count", 1.0), ("wall_count", "3"),
    ("wall_min_len", 0), ("wall_min_len", -3), ("wall_min_len", 2.0),
    ("wall_max_len", 0), ("wall_max_len", 2.5),
    ("min_start_goal_distance", -1.0), ("min_start_goal_distance", float("nan")),
    ("min_start_goal_distance", 27.0),  # > 19 * sqrt(2), the farthest two cells of a 20-grid
    ("min_start_goal_distance", float("inf")), ("min_start_goal_distance", "8"),
    ("diagonal", "diag"), ("diagonal", "FREE"), ("diagonal", None),
    ("max_attempts", 0), ("max_attempts", -1), ("max_attempts", 1.5),
])
def test_bad_field_raises_config_error_naming_it(field, value):
    with pytest.raises(ConfigError) as info:
        WorldConfig(**{field: value})
    assert info.value.field == field
    msg = str(info.value)
    assert msg.startswith(field + ":") and "\n" not in msg
    assert "expected" in msg


def test_inverted_wall_lengths_name_wall_max_len():
    with pytest.raises(ConfigError) as info:
        WorldConfig(wall_count=1, wall_min_len=6, wall_max_len=5)
    assert info.value.field == "wall_max_len" and "wall_min_len" in str(info.value)
    with pytest.raises(ConfigError):  # inverted even without walls
        WorldConfig(wall_count=0, wall_min_len=6, wall_max_len=5)


def test_walls_longer_than_grid_rejected():
    with pytest.raises(ConfigError) as info:
        WorldConfig(size=8, min_start_goal_distance=3.0, wall_count=2, wall_min_len=3, wall_max_len=9)
    assert info.value.field == "wall_max_len" and "size" in str(info.value)
    WorldConfig(size=8, min_start_goal_distance=3.0, wall_count=2, wall_min_len=3, wall_max_len=8)


def test_boundary_values_accepted():
    WorldConfig(size=2, min_start_goal_distance=S2)
    WorldConfig(obstacle_prob=0.0)
    WorldConfig(obstacle_prob=1.0)
    WorldConfig(min_start_goal_distance=0.0)
    WorldConfig(size=np.int64(12), obstacle_prob=np.float32(0.2), min_start_goal_distance=5)


def test_config_is_frozen():
    with pytest.raises(Exception):
        WorldConfig().size = 5


# ----------------------------------------------------------------------------- ASCII maps

MAP = """
..#G
.#..
S...
"""


def test_from_ascii_north_up():
    w = GridWorld.from_ascii(MAP)
    assert w.occupancy.dtype == np.bool_ and w.occupancy.shape == (3, 4)
    assert w.start == (0, 0) and w.goal == (3, 2)
    assert w.occupancy[2, 2] and w.occupancy[1, 1] and w.occupancy.sum() == 2
    assert w.size == 4


def test_render_round_trip_and_path():
    w = GridWorld.from_ascii(MAP)
    assert w.render() == "..#G\n.#..\nS..."
    assert str(w) == w.render()
    path = [(0, 0), (1, 0), (2, 1), (3, 2)]
    assert w.render(path) == "..#G\n.#*.\nS*.."
    assert GridWorld.from_ascii(w.render(path)) == w


def test_render_round_trip_random():
    rng = np.random.default_rng(4)
    for _ in range(50):
        occ = rng.random((int(rng.integers(2, 12)), int(rng.integers(2, 12)))) < 0.3
        free = np.argwhere(~occ)
        if len(free) < 2:
            continue
        (sy, sx), (gy, gx) = free[rng.choice(len(free), 2, replace=False)]
        w = GridWorld(occ, (int(sx), int(sy)), (int(gx), int(gy)))
        text = w.render()
        want = []
        for y in range(occ.shape[0] - 1, -1, -1):  # north (largest y) printed first
            row = ""
            for x in range(occ.shape[1]):
                row += "S" if (x, y) == w.start else "G" if (x, y) == w.goal else "#" if occ[y, x] else "."
            want.append(row)
        assert text == "\n".join(want)
        assert GridWorld.from_ascii(text) == w


@pytest.mark.parametrize("text, what", [
    ("S..\n..", "ragged"),
    ("S.x\n..G", "unknown character"),
    ("...\n..G", "exactly one S"),
    ("S.S\n..G", "exactly one S"),
    ("S..\n...", "exactly one G"),
    ("", "empty"),
])
def test_from_ascii_rejects_bad_maps(text, what):
    with pytest.raises(MapError, match=what):
        GridWorld.from_ascii(text)


def test_world_equality():
    a = GridWorld.from_ascii(MAP)
    b = GridWorld.from_ascii(MAP)
    assert a == b
    assert a != GridWorld(a.occupancy, a.start, (3, 1))
    occ = a.occupancy.copy()
    occ[0, 3] = True
    assert a != GridWorld(occ, a.start, a.goal)


# ----------------------------------------------------------------------------- generator

def test_same_generator_seed_same_world_and_uses_only_the_generator():
    c = WorldConfig(obstacle_prob=0.2, wall_count=2)
    a = generate_world(c, np.random.default_rng(123))
    np.random.seed(0)  # global state must not matter
    b = generate_world(c, np.random.default_rng(123))
    assert a == b
    assert a != generate_world(c, np.random.default_rng(124))


GUARANTEE_CONFIGS = [
    WorldConfig(),
    WorldConfig(obstacle_prob=0.3, wall_count=3, diagonal="no-corner-cut"),
    WorldConfig(size=15, obstacle_prob=0.2, wall_count=2, wall_min_len=2, wall_max_len=6,
                min_start_goal_distance=12.0, diagonal="free"),
]


@pytest.mark.parametrize("config", GUARANTEE_CONFIGS, ids=["default", "walls-ncc", "size15-far"])
def test_generator_guarantees_on_1000_seeds(config):
    for seed in range(1000):
        w = generate_world(config, np.random.default_rng(seed))
        occ = w.occupancy
        assert occ.shape == (config.size, config.size) and occ.dtype == np.bool_
        (sx, sy), (gx, gy) = w.start, w.goal
        assert 0 <= sx < config.size and 0 <= sy < config.size
        assert 0 <= gx < config.size and 0 <= gy < config.size
        assert not occ[sy, sx] and not occ[gy, gx]
        assert math.hypot(sx - gx, sy - gy) >= config.min_start_goal_distance
        d = cost_to_go(occ, w.goal, config.diagonal)
        assert np.isfinite(d[sy, sx]), f"seed {seed}: start and goal not connected under {config.diagonal}"


@pytest.mark.parametrize("p", [0.1, 0.3])
def test_obstacle_density_near_obstacle_prob(p):
    # Each cell is blocked independently with probability p, so over n cells the blocked
    # fraction has standard deviation sqrt(p (1-p) / n). The start and goal cells are always
    # free, so they are left out of n. Accepting a world also conditions on a handful of cells
    # (a rejected start/goal candidate is a blocked cell; a rejected world was too dense to
    # connect), which moves the mean by at most about one cell per world: 1 / (size^2 - 2).
    # Bound: 5 standard deviations plus that selection allowance (seeds are fixed, so the test
    # is deterministic; at 5 sigma an unbiased generator would fail for < 1 in 10^6 seed sets).
    config = WorldConfig(obstacle_prob=p)
    blocked = cells = 0
    for seed in range(1000):
        occ = generate_world(config, np.random.default_rng(10_000 + seed)).occupancy
        blocked += int(occ.sum())
        cells += occ.size - 2
    density = blocked / cells
    bound = 5 * math.sqrt(p * (1 - p) / cells) + 1 / (config.size ** 2 - 2)
    assert abs(density - p) <= bound, (density, p, bound)


def test_no_obstacles_no_walls_gives_an_empty_grid():
    c = WorldConfig(obstacle_prob=0.0)
    for seed in range(50):
        assert not generate_world(c, np.random.default_rng(seed)).occupancy.any()


def _runs(line):
    """Lengths of the maximal runs of True in a 1-D bool array, with their start index."""
    out, start = [], None
    for i, v in enumerate(list(line) + [False]):
        if v and start is None:
            start = i
        elif not v and start is not None:
            out.append((start, i - start))
            start = None
    return out


def test_single_wall_is_one_straight_segment_of_allowed_length():
    # With obstacle_prob = 0 the only blocked cells are the wall's.
    c = WorldConfig(obstacle_prob=0.0, wall_count=1, wall_min_len=3, wall_max_len=10)
    lengths, orientations = [], []
    xs, ys = set(), set()
    for seed in range(1000):
        occ = generate_world(c, np.random.default_rng(seed)).occupancy
        cells = np.argwhere(occ)  # (y, x)
        assert len(cells) > 0
        rows, cols = set(cells[:, 0].tolist()), set(cells[:, 1].tolist())
        if len(cells) == 1:
            pytest.fail(f"seed {seed}: a wall of length 1 (min is 3)")
        if len(rows) == 1:  # horizontal
            (y,) = rows
            segs = _runs(occ[y])
            orientations.append("h")
        else:
            assert len(cols) == 1, f"seed {seed}: wall cells neither in one row nor one column"
            (x,) = cols
            segs = _runs(occ[:, x])
            orientations.append("v")
        assert len(segs) == 1, f"seed {seed}: wall not contiguous"
        lengths.append(segs[0][1])
        xs.update(cells[:, 1].tolist())
        ys.update(cells[:, 0].tolist())
    assert set(lengths) == set(range(3, 11))
    assert min(lengths) >= 3 and max(lengths) <= 10
    # Uniform length: each of the 8 lengths has probability 1/8, count 125 +- 10.5 (sd) in 1000.
    counts = np.bincount(lengths, minlength=11)[3:]
    assert np.all(np.abs(counts - 125) <= 50), counts
    # Horizontal or vertical with probability 1/2: 500 +- 15.8 (sd).
    assert abs(orientations.count("h") - 500) <= 80
    # Walls reach every edge of the grid (and never past it: indexing would have failed).
    assert min(xs) == 0 and max(xs) == c.size - 1 and min(ys) == 0 and max(ys) == c.size - 1


def test_full_length_wall_spans_the_grid():
    c = WorldConfig(size=10, obstacle_prob=0.0, wall_count=1, wall_min_len=10, wall_max_len=10,
                    min_start_goal_distance=3.0)
    for seed in range(100):
        w = generate_world(c, np.random.default_rng(seed))
        occ = w.occupancy
        full_rows = np.flatnonzero(occ.all(axis=1))
        full_cols = np.flatnonzero(occ.all(axis=0))
        assert occ.sum() == 10 and len(full_rows) + len(full_cols) == 1
        # The wall splits the grid: start and goal must be on the same side.
        if len(full_rows):
            assert (w.start[1] < full_rows[0]) == (w.goal[1] < full_rows[0])
        else:
            assert (w.start[0] < full_cols[0]) == (w.goal[0] < full_cols[0])


def test_several_walls_every_cell_on_a_long_enough_run():
    # Walls may cross or overlap, but every wall cell lies on a horizontal or vertical run of
    # blocked cells at least wall_min_len long, and the union holds at most wall_count*max cells.
    c = WorldConfig(obstacle_prob=0.0, wall_count=3, wall_min_len=4, wall_max_len=7)
    for seed in range(1000):
        occ = generate_world(c, np.random.default_rng(seed)).occupancy
        assert 4 <= occ.sum() <= 21
        hrun = np.zeros(occ.shape, int)
        vrun = np.zeros(occ.shape, int)
        for y in range(c.size):
            for s, n in _runs(occ[y]):
                hrun[y, s:s + n] = n
        for x in range(c.size):
            for s, n in _runs(occ[:, x]):
                vrun[s:s + n, x] = n
        assert np.all(np.maximum(hrun, vrun)[occ] >= 4), f"seed {seed}"


# ----------------------------------------------------------------------------- failures

def test_all_blocked_names_the_start_goal_constraint():
    c = WorldConfig(obstacle_prob=1.0, max_attempts=5)
    with pytest.raises(WorldGenerationError) as info:
        generate_world(c, np.random.default_rng(0))
    msg = str(info.value)
    assert "no free start and goal cells" in msg and "obstacle_prob=1" in msg and "5 attempts" in msg
    assert "\n" not in msg


def test_unreachable_in_practice_min_distance_names_distance():
    # 26.8 <= 19*sqrt(2) is a legal value, but only the two corner pairs qualify: random
    # candidates practically never hit them.
    c = WorldConfig(min_start_goal_distance=26.8, max_attempts=20)
    with pytest.raises(WorldGenerationError, match=r"distance >= 26\.8"):
        generate_world(c, np.random.default_rng(0))


def test_disconnected_worlds_name_the_diagonal_rule():
    c = WorldConfig(obstacle_prob=0.7, diagonal="no-corner-cut", max_attempts=30)
    with pytest.raises(WorldGenerationError, match="connected under diagonal rule 'no-corner-cut'"):
        generate_world(c, np.random.default_rng(0))


@pytest.mark.parametrize("size", [2, 3, 4, 7, 10, 12, 20])
def test_largest_accepted_min_distance_is_attainable(size):
    # The largest min distance WorldConfig accepts must be one that two cells (opposite corners)
    # actually have; otherwise it is "a min distance no two cells can have".
    far = (size - 1) * S2
    c = WorldConfig(size=size, obstacle_prob=0.0, min_start_goal_distance=far, max_attempts=2000)
    w = generate_world(c, np.random.default_rng(1))
    assert {w.start, w.goal} in ({(0, 0), (size - 1, size - 1)}, {(0, size - 1), (size - 1, 0)})
