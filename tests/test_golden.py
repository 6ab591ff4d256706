"""Golden values: the reproducibility contract pinned with literals.

A* paths and their tie-breaks on small hand-drawn maps (both diagonal rules), the goal-closest
tie-break of the expert, and the sha256 of whole datasets (for each dataset expert). A change to any of these changes what
a config and a seed produce; if that is on purpose, say so and update the literal here.
(The literal draws of the numba PCG64 port are in ``tests/test_rng.py``.)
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


def dataset_sha256(df) -> str:
    """sha256 over each column's name, dtype and little-endian bytes, in COLUMNS order
    (independent of Parquet and of pandas' text formatting)."""
    h = hashlib.sha256()
    for c in COLUMNS:
        a = np.ascontiguousarray(df[c].to_numpy().astype(np.dtype(DTYPES[c]).newbyteorder("<")))
        h.update(c.encode())
        h.update(a.dtype.str.encode())
        h.update(a.tobytes())
    return h.hexdigest()


LEGACY = "astar-goal"
DATASETS = {
    # The legacy expert: the digests recorded before the core's deduplication (commit 25daeda),
    # unchanged since; the same configs once named no expert (it was the only one).
    "paper-3k, astar-goal": (replace(preset("paper-3k"), expert=LEGACY), 35658,
                             "58fb66ba1bfa8dd4087a3662842d01e6b9e53a0aa775695a00e4fc4986294b60"),
    "paper-10k-3walls, runs=500, astar-goal": (replace(preset("paper-10k-3walls"), runs=500, expert=LEGACY), 6186,
                                               "cf4843518b7e3fd21cb7a5f06dee6343d85b84d5862ba39124134d2270eaf63a"),
    "no-corner-cut, 2 walls, seed 7, runs=500, astar-goal": (
        DatasetConfig(runs=500, world=WorldConfig(diagonal="no-corner-cut", wall_count=2), seed=7, expert=LEGACY), 6758,
        "9db58370a072e7230db3070b0c2d8d870ff54b57e0f5218a9705aeaf2e598879"),
    # The presets' expert since issue 10 (the labels changed on purpose; same rows per run).
    "paper-3k": (preset("paper-3k"), 35658,
                 "80ce30d88e3a65a8fde674c3fbb9a17fd50f58084160b21bab02806bd03e9d05"),
    "paper-10k-3walls, runs=500": (replace(preset("paper-10k-3walls"), runs=500), 6186,
                                   "f77b18a260aba0491c6207fa1a897dfac8484f40ab090c5a14e27126a82f7c85"),
    # The default expert outside the presets, bearing (issue 10).
    "no-corner-cut, 2 walls, seed 7, runs=500": (
        DatasetConfig(runs=500, world=WorldConfig(diagonal="no-corner-cut", wall_count=2), seed=7), 6758,
        "fd6f9af92deb6f3fe6a74914b0e60b049b6a13d77e76d31115ae4641e888b821"),
    "paper-3k, bearing": (replace(preset("paper-3k"), expert="bearing"), 35658,
                          "addcaa6d5363fe97eff4ac353de10ac53d4aca4d579e78065c60bbe60553be01"),
}
"""(config, rows, sha256)."""


def test_expert_of_each_digest():
    assert {name: c.expert for name, (c, _, _) in DATASETS.items()} == {
        "paper-3k, astar-goal": LEGACY, "paper-10k-3walls, runs=500, astar-goal": LEGACY,
        "no-corner-cut, 2 walls, seed 7, runs=500, astar-goal": LEGACY, "paper-3k": "paper",
        "paper-10k-3walls, runs=500": "paper", "no-corner-cut, 2 walls, seed 7, runs=500": "bearing",
        "paper-3k, bearing": "bearing"}


@pytest.mark.parametrize("name", list(DATASETS))
def test_dataset_digests(name):
    config, rows, digest = DATASETS[name]
    df = generate_dataset(config)
    assert len(df) == rows
    assert dataset_sha256(df) == digest


@pytest.mark.parametrize("name", ["paper-10k-3walls, runs=500", "paper-10k-3walls, runs=500, astar-goal",
                                  "no-corner-cut, 2 walls, seed 7, runs=500"])
def test_dataset_digest_does_not_depend_on_workers(name):
    config, rows, digest = DATASETS[name]
    assert dataset_sha256(generate_dataset(replace(config, workers=2))) == digest
