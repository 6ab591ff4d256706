"""Golden values: the reproducibility contract pinned with literals.

A* paths and their tie-breaks on small hand-drawn maps (both diagonal rules), the goal-closest
tie-break of the expert, and the sha256 of whole datasets (for each dataset expert). A change to any of these changes what
a config and a seed produce; if that is on purpose, say so and update the literal here.
(The literal draws of the numba PCG64 port are in ``tests/test_rng.py``.)

Every dataset column is bit-identical on every machine (docs/design.md, "What is reproducible
where"): the integer columns by construction, the two float columns because they are computed
with correctly rounded operations only (:mod:`gridnav.portable`). Each dataset has two digests:
one over the integer columns alone (positions, sensors, labels, run ids) and one over every
column, so a failure says whether the labels moved or only a float feature did. ``.ci/run``
runs this module a second time with numpy's AVX-512 kernels switched off.
"""

import hashlib
import math
from dataclasses import replace

import numpy as np
import pytest

from gridnav import GridWorld
from gridnav.dataset import COLUMNS, DTYPES, DatasetConfig, generate_dataset, preset
from gridnav.evaluate import EvalConfig, ExpertPolicy, run_episodes
from gridnav.expert import astar_with_cost, optimal_moves
from gridnav.world import WorldConfig

pytestmark = pytest.mark.golden

MAPS = {
    # Around one block: four equal-cost ways; the documented tie-break picks these.
    "detour": """
        .......
        S..#..G
        .......
    """,
    # A diagonal of blocks: `free` squeezes through it, `no-corner-cut` goes round.
    "squeeze": """
        ....#G
        ...#..
        ..#...
        S.....
    """,
    "room": """
        G...#....
        .##.#.##.
        .#..#..#.
        .#.###.#.
        ...#S..#.
        .#.#.###.
        .#.......
    """,
}

R2 = math.sqrt(2.0)
PATHS = {
    ("detour", "free"): (4 + 2 * R2, [(0, 1), (1, 1), (2, 0), (3, 0), (4, 1), (5, 1), (6, 1)]),
    ("detour", "no-corner-cut"): (4 + 2 * R2, [(0, 1), (1, 1), (2, 0), (3, 0), (4, 0), (5, 1), (6, 1)]),
    ("squeeze", "free"): (2 + 3 * R2, [(0, 0), (1, 0), (2, 0), (3, 1), (4, 2), (5, 3)]),
    ("squeeze", "no-corner-cut"): (4 + 2 * R2, [(0, 0), (1, 0), (2, 0), (3, 0), (4, 1), (5, 2), (5, 3)]),
    ("room", "free"): (4 + 4 * R2, [(4, 2), (4, 1), (3, 0), (2, 1), (1, 2), (0, 3), (0, 4), (0, 5), (0, 6)]),
    ("room", "no-corner-cut"): (12.0, [(4, 2), (4, 1), (4, 0), (3, 0), (2, 0), (2, 1), (2, 2), (1, 2), (0, 2),
                                       (0, 3), (0, 4), (0, 5), (0, 6)]),
}
"""(cost in cells, the path A* returns) per (map, diagonal rule)."""

START_MASKS = {("detour", "free"): 0b00001110, ("detour", "no-corner-cut"): 0b00001110,
               ("squeeze", "free"): 0b00000100, ("squeeze", "no-corner-cut"): 0b00000100,
               ("room", "free"): 0b00010000, ("room", "no-corner-cut"): 0b00010000}
"""Every optimal move at the start (bit i = direction i)."""


@pytest.mark.parametrize("name, rule", list(PATHS))
def test_astar_paths_and_tie_breaks_on_hand_drawn_maps(name, rule):
    w = GridWorld.from_ascii(MAPS[name])
    path, cost = astar_with_cost(w.occupancy, w.start, w.goal, rule)
    want_cost, want_path = PATHS[name, rule]
    assert path == want_path
    assert cost == pytest.approx(want_cost, abs=1e-12)
    assert int(optimal_moves(w.occupancy, w.goal, rule)[w.start[1], w.start[0]]) == START_MASKS[name, rule]


@pytest.mark.parametrize("rule", ["free", "no-corner-cut"])
def test_expert_breaks_an_exact_bearing_tie_to_the_lowest_index(rule):
    # From S the goal lies exactly north-west (bearing 7*pi/4); the block takes NW away and
    # leaves N and W, both optimal and both pi/4 off the bearing: the expert takes N (0).
    w = GridWorld.from_ascii("""
        G..
        .#.
        ..S
    """)
    assert int(optimal_moves(w.occupancy, w.goal, rule)[0, 2]) == 0b01000001
    (ep,) = run_episodes(ExpertPolicy(), [w], EvalConfig(diagonal=rule))
    assert ep.actions == ([0, 7, 6] if rule == "free" else [0, 0, 6, 6])
    assert ep.outcome == "success"


FLOAT_COLUMNS = ("distance_to_goal", "goal_direction")


def dataset_sha256(df, columns=COLUMNS) -> str:
    """sha256 over each column's name, dtype and little-endian bytes, in COLUMNS order
    (independent of Parquet and of pandas' text formatting)."""
    h = hashlib.sha256()
    for c in columns:
        a = np.ascontiguousarray(df[c].to_numpy().astype(np.dtype(DTYPES[c]).newbyteorder("<")))
        h.update(c.encode())
        h.update(a.dtype.str.encode())
        h.update(a.tobytes())
    return h.hexdigest()


def integer_sha256(df) -> str:
    """:func:`dataset_sha256` over the integer columns only (every column but the goal features)."""
    return dataset_sha256(df, [c for c in COLUMNS if c not in FLOAT_COLUMNS])


LEGACY = "astar-goal"
DATASETS = {
    # The legacy expert: the integer digests recorded before the core's deduplication (commit
    # 25daeda), unchanged since; the same configs once named no expert (it was the only one).
    "paper-3k, astar-goal": (
        replace(preset("paper-3k"), expert=LEGACY), 35658,
        "bc4ee2f6ca533dc6be1a126d39b751e5640f0c48593ad49ca771ed85ed3f644c",
        "07023a369831309c01d250ddbb8b3b4dce960431aa367743cf68535dff6d4d8a"),
    "paper-10k-3walls, runs=500, astar-goal": (
        replace(preset("paper-10k-3walls"), runs=500, expert=LEGACY), 6186,
        "45a079cc8d59106adb5ae8d4503d7455b83a95bcc17def6fec3d14030915b057",
        "2e3d68ccffa525865b709a8abd25ebb01fcec7937cb4f51e48167d6259677492"),
    "no-corner-cut, 2 walls, seed 7, runs=500, astar-goal": (
        DatasetConfig(runs=500, world=WorldConfig(diagonal="no-corner-cut", wall_count=2), seed=7, expert=LEGACY), 6758,
        "e76ae8480e791e189642a4ddd1f45e7e110708a67fa6e7abcd78674b34509f22",
        "e3af233197d471068429902383163eb2d3c2b4d5c7147d4237af6ffc65f075df"),
    # The presets' expert since issue 10 (the labels changed on purpose; same rows per run).
    "paper-3k": (
        preset("paper-3k"), 35658,
        "9b778fb2a378bc7667ae0dbae86a2dc5a189973d98a5de45f619ae469136480c",
        "4fe41f7e706b329fbb5d9c2add9d376ff65c7de986148c04101ce11dc7a139b6"),
    "paper-10k-3walls, runs=500": (
        replace(preset("paper-10k-3walls"), runs=500), 6186,
        "44fad883e52bd8f1d2213440896ac212e202ef0bc493c36ea9b1b1d73460a125",
        "323377e5a0f6401bbc6361afbea6ba1e64aad805050d81ab12e6c08c22a2e521"),
    # The default expert outside the presets, bearing (issue 10).
    "no-corner-cut, 2 walls, seed 7, runs=500": (
        DatasetConfig(runs=500, world=WorldConfig(diagonal="no-corner-cut", wall_count=2), seed=7), 6758,
        "4285dd0e1aca34297cf69406a0c918adb24bf64d1b2eb1ee756e74493cdd9b44",
        "dcd94993d3fb46142a6fc6444b9192484cb97df69d3579f49951537c6e9f68b4"),
    "paper-3k, bearing": (
        replace(preset("paper-3k"), expert="bearing"), 35658,
        "85472f10ff2857de0f435868d1e277cce4e1552ce2ff85d1deec7808a15dccfd",
        "09a652cbcdf5e7b0e71c377ef8c6bd2d002dd7f0d2676e4f37315dc8d5bd5d52"),
}
"""(config, rows, sha256 of the integer columns, sha256 of every column). The integer digests
are those of the code before the portable goal features (issue 20); the full digests changed
then, with ``goal_direction`` only (it was numpy's ``arctan2``, whose AVX-512 kernel differs in
the last bit)."""


def test_expert_of_each_digest():
    assert {name: c.expert for name, (c, *_) in DATASETS.items()} == {
        "paper-3k, astar-goal": LEGACY, "paper-10k-3walls, runs=500, astar-goal": LEGACY,
        "no-corner-cut, 2 walls, seed 7, runs=500, astar-goal": LEGACY, "paper-3k": "paper",
        "paper-10k-3walls, runs=500": "paper", "no-corner-cut, 2 walls, seed 7, runs=500": "bearing",
        "paper-3k, bearing": "bearing"}


@pytest.mark.parametrize("name", list(DATASETS))
def test_dataset_digests(name):
    config, rows, integers, digest = DATASETS[name]
    df = generate_dataset(config)
    assert len(df) == rows
    assert integer_sha256(df) == integers
    assert dataset_sha256(df) == digest


@pytest.mark.parametrize("name", ["paper-10k-3walls, runs=500", "paper-10k-3walls, runs=500, astar-goal",
                                  "no-corner-cut, 2 walls, seed 7, runs=500"])
def test_dataset_digest_does_not_depend_on_workers(name):
    config, rows, integers, digest = DATASETS[name]
    assert dataset_sha256(generate_dataset(replace(config, workers=2))) == digest
