"""The classical policies under the robot's own observations: bug2 and mapping escape a U-shaped
trap that a memoryless Random Forest cannot, plan only on what their rays have shown, and run
in lockstep and one episode at a time alike; the belief map follows the grid's ray rule."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gridnav.dagger import fit
from gridnav.dataset import DatasetConfig, generate_dataset
from gridnav.evaluate import EvalConfig, ModelPolicy, evaluate, eval_worlds, observe, run_episodes
from gridnav.backend import GridBackend
from gridnav.models import make_model
from gridnav.policies import BeliefMaps, Bug2Policy, MappingPolicy, egocentric_crops, goal_cells, line_cells
from gridnav.policies.beliefs import BLOCKED, FREE, UNKNOWN
from gridnav.world import GridWorld, WorldConfig

ROOT = Path(__file__).resolve().parents[1]

U_TRAP = """
....................
.........G..........
....................
....................
...###########......
...#.........#......
...#.........#......
...#.........#......
...#....S....#......
...#.........#......
....................
....................
"""

WALLED_OFF = """
.........
..G......
.........
#########
.........
....S....
"""


@pytest.fixture(scope="module")
def paper_rf():
    """The paper's memoryless policy: a Random Forest on dist+dir, behaviour-cloned on 3-wall worlds."""
    df = generate_dataset(DatasetConfig(runs=120, seed=1, world=WorldConfig(wall_count=3)))
    return fit(lambda: make_model("rf", random_state=0, n_estimators=10), "dist+dir", df)


def run_one(policy, world, **kw):
    return run_episodes(policy, [world], EvalConfig(**kw))[0]


def test_u_trap_defeats_the_memoryless_policy_and_not_the_planners(paper_rf):
    w = GridWorld.from_ascii(U_TRAP)
    rf = run_one(ModelPolicy(paper_rf, "dist+dir"), w)
    assert rf.outcome != "success"
    for policy, most in ((MappingPolicy(), 40), (Bug2Policy(), 40)):
        ep = run_one(policy, w)
        assert ep.outcome == "success", (policy.name, ep.outcome, w.render(ep.cells))
        assert ep.steps <= most  # optimum 16 moves; the cup costs a detour, not a wander
    # bug2 leaves the cup round its east side: the hit point is under the top wall, on the m-line
    ep = run_one(Bug2Policy(), w)
    assert (8, 6) in ep.cells and max(x for x, _ in ep.cells) == 14


INLET = """
............
......G.....
............
..########..
..###.####..
..###.####..
............
............
......S.....
............
"""


@pytest.mark.parametrize("make", [Bug2Policy, MappingPolicy])
def test_a_memory_policy_backing_out_of_a_dead_end_is_not_a_loop(make):
    """Both follow the wall into a 2-cell inlet and back out through the cell they entered by;
    the paper's loop rule would end that as a loop, but it applies to memoryless policies only."""
    w = GridWorld.from_ascii(INLET)
    ep = run_one(make(), w)
    assert ep.outcome == "success" and ep.loop_window == 0
    assert ep.cells[3:6] == [(5, 4), (5, 5), (5, 4)]  # in and out again

    class Forgetful(make):
        memoryless = True  # a wrong declaration: the rule applies, and cuts the episode off

    ep = run_one(Forgetful(), w)
    assert ep.outcome == "loop" and ep.steps == 5


WALL_TO_THE_EDGE = """
............
........G...
............
..##########
............
....S.......
............
"""


def test_bug2_turns_back_where_the_wall_meets_the_arena_edge():
    """The goal lies north-east, so bug2 follows the wall east; the wall runs into the arena's
    east edge, and following on would take it round the whole arena (past the step cap)."""
    w = GridWorld.from_ascii(WALL_TO_THE_EDGE)
    ep = run_one(Bug2Policy(), w)
    assert ep.outcome == "success" and ep.steps <= 26, w.render(ep.cells)
    xs = [x for x, _ in ep.cells]
    assert xs.index(11) < xs.index(1)  # east to the edge first, then back west round the end
    assert all(y <= 5 for _, y in ep.cells)  # never along the arena's south and west edges
    ep = run_one(Bug2Policy(reverse_at_edge=False), w)
    assert ep.outcome == "timeout" and (0, 0) in ep.cells  # it followed the edge round


def test_bug2_takes_a_new_hit_point_instead_of_declaring_failure():
    """A single blocked cell on the m-line touches a wall at a corner: bug2 squeezes round the
    cell alone and returns to its hit point. Declaring failure there is wrong (the goal is in
    open space); with ``rehit`` the m-line cell past the cell is a new hit point on the wall."""
    occ = np.zeros((20, 20), bool)
    occ[9, 7] = True
    occ[8, 8:14] = True
    w = GridWorld(occ, (2, 16), (14, 0))
    old = Bug2Policy(rehit=False)
    run_one(old, w)
    assert old._bugs[0].failed
    new = Bug2Policy()
    ep = run_one(new, w)
    assert ep.outcome == "success" and not new._bugs[0].failed and ep.steps <= 25


def drive(policy, world, steps):
    """Step one episode by hand (run_episodes needs a reachable goal); returns the cells."""
    policy.reset([world], "free")
    b = GridBackend(world)
    b.reset(world.start)
    cells = [b.cell]
    for _ in range(steps):
        b.step(int(policy.act(observe([b], [world.goal]), np.array([0]))[0]))
        cells.append(b.cell)
    return cells


def test_bug2_declares_failure_on_an_unreachable_goal():
    w = GridWorld.from_ascii(WALLED_OFF)  # the goal lies behind a wall spanning the world
    pol = Bug2Policy()
    cells = drive(pol, w, 60)
    assert pol._bugs[0].failed  # it traced the whole boundary back to a state it had been in
    assert all(y <= 1 for _, y in cells)


def test_mapping_keeps_replanning_when_the_goal_is_walled_off():
    w = GridWorld.from_ascii(WALLED_OFF)
    pol = MappingPolicy()
    cells = drive(pol, w, 40)
    assert all(y <= 1 for _, y in cells)  # never through the wall
    assert len(set(cells)) >= 9  # it explores the row, looking for a way round


def test_mapping_uses_only_what_its_rays_showed():
    w = GridWorld.from_ascii(U_TRAP)
    pol = MappingPolicy()
    pol.reset([w], "free")
    b = GridBackend(w)
    b.reset(w.start)
    obs = observe([b], [w.goal])
    pol.act(obs, np.array([0]))
    st = pol.maps.state(0)
    # from S (8, 3): north 3 free then the top wall at (8, 7); east 4 free then (13, 3)
    assert [st[y, 8] for y in range(3, 8)] == [FREE, FREE, FREE, FREE, BLOCKED]
    assert st[3, 13] == BLOCKED and st[3, 12] == FREE
    assert st[7, 10] == UNKNOWN  # a wall cell no ray has reached
    # the blocked ends of N, NE, E, W and NW; SE, S and SW run to the world's edge
    assert sorted(zip(*np.nonzero(pol.maps.occupancy(0)))) == [(3, 3), (3, 13), (7, 4), (7, 8), (7, 12)]


def test_goal_cell_from_distance_and_bearing():
    rng = np.random.default_rng(3)
    x, y, gx, gy = (rng.integers(0, 50, 200) for _ in range(4))
    from gridnav.sensors import goal_features

    d, b = goal_features(x, y, gx, gy)
    got = goal_cells({"cell_x": x, "cell_y": y, "distance_to_goal": d, "goal_direction": b})
    assert np.array_equal(got, np.column_stack([gx, gy]))


def test_belief_rounds_float_readings_like_the_grid():
    maps = BeliefMaps(1, 6)
    obs = {f"sensor_{i}": np.array([0.0]) for i in range(8)}
    obs["sensor_2"] = np.array([2.4])  # east: 2 free cells, then blocked
    obs["sensor_0"] = np.array([1.6])  # north: 2 free cells, then blocked
    obs.update(cell_x=np.array([1]), cell_y=np.array([1]))
    maps.update(obs, np.array([0]))
    st = maps.state(0)
    assert [st[1, x] for x in range(1, 5)] == [FREE, FREE, FREE, BLOCKED]
    assert [st[y, 1] for y in range(1, 5)] == [FREE, FREE, FREE, BLOCKED]
    # seen free once more than blocked: free again (noise cannot wall a cell seen free)
    obs["sensor_2"] = np.array([3.0])
    maps.update(obs, np.array([0]))
    assert maps.state(0)[1, 4] == FREE


def test_egocentric_crop_is_north_up_and_pads_outside_as_blocked():
    maps = BeliefMaps(1, 4)
    maps.free[0, 0, 0] = 1
    maps.blocked[0, 1, 0] = 1  # the cell north of (0, 0)
    crop = egocentric_crops(maps, [0], [0], [0], 1)[0]
    assert crop.shape == (2, 3, 3)
    assert crop[0, 1, 1] == 1 and crop[1, 0, 1] == 1  # centre free; north (row 0) blocked
    assert crop[1, 2, 1] == 1 and crop[1, 1, 0] == 1  # south and west lie outside: blocked
    assert crop[:, 1, 2].sum() == 0  # east: unknown


def test_line_cells_are_8_connected_and_end_at_the_goal():
    cells = line_cells((2, 1), (9, 5))
    assert cells[0] == (2, 1) and cells[-1] == (9, 5)
    assert all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1 for a, b in zip(cells, cells[1:]))


@pytest.mark.parametrize("make", [MappingPolicy, Bug2Policy])
def test_lockstep_equals_one_at_a_time(make):
    worlds = eval_worlds(WorldConfig(wall_count=3), 25, 4)
    a = run_episodes(make(), worlds, EvalConfig(), lockstep=True)
    b = run_episodes(make(), worlds, EvalConfig(), lockstep=False)
    assert [e.cells for e in a] == [e.cells for e in b]


def test_planners_on_3_wall_worlds_beat_the_paper_policy(paper_rf):
    """A fixed small setting (200 worlds, seed 11): mapping succeeds on >= 0.98, bug2 >= 0.97
    (0.99; 0.95 without its rehit and edge rules), the memoryless forest trained above on far less."""
    wc = WorldConfig(wall_count=3)
    mapping, _ = evaluate(MappingPolicy(), wc, 200, 11)
    bug2, _ = evaluate(Bug2Policy(), wc, 200, 11)
    rf, _ = evaluate(ModelPolicy(paper_rf, "dist+dir"), wc, 200, 11)
    assert mapping["success_rate"] >= 0.98
    assert bug2["success_rate"] >= 0.97
    assert mapping["success_rate"] >= rf["success_rate"] + 0.1


def test_planners_drive_in_physics():
    pytest.importorskip("pymunk")
    import physics  # noqa: F401  (registers the backend)

    wc = WorldConfig(wall_count=3, diagonal="no-corner-cut")
    s, eps = evaluate(MappingPolicy(), wc, 20, 2, EvalConfig(backend="physics"))
    assert s["success_rate"] >= 0.9
    s, _ = evaluate(Bug2Policy(), wc, 20, 2, EvalConfig(backend="physics"))
    assert s["success_rate"] >= 0.6


def test_cli_evaluates_bug2_and_mapping(tmp_path):
    import json

    from gridnav.app.cli import main

    for name in ("bug2", "mapping"):
        out = tmp_path / f"{name}.json"
        assert main(["evaluate", "--policy", name, "--worlds", "30", "--walls", "3", "--json", str(out)]) == 0
        rec = json.loads(out.read_text())
        assert rec["episodes"] == 30 and rec["success_rate"] >= 0.8


def test_map_feature_model_dagger_saves_and_reloads_as_a_map_policy(tmp_path):
    import json

    from gridnav.app.args import load_policy
    from gridnav.app.cli import main
    from gridnav.mapfeatures import MapFeaturePolicy

    out = tmp_path / "m"
    assert main(["dagger", "--model", "rf", "--features", "egomap", "--expert", "mapping", "--runs", "15",
                 "--iterations", "1", "--walls", "3", "--eval-worlds", "10", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    policy = load_policy(str(out))
    assert isinstance(policy, MapFeaturePolicy) and m["features"] == "egomap"
    worlds = eval_worlds(WorldConfig(wall_count=3), 10, 1)
    a = run_episodes(policy, worlds, EvalConfig(), lockstep=True)
    b = run_episodes(load_policy(str(out / "iteration_1")), worlds, EvalConfig(), lockstep=False)
    assert [e.actions for e in a] == [e.actions for e in b]  # the folder's final model, one map per episode


def test_example_runs_headless_in_seconds():
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "memory_and_maps.py"), "--runs", "15", "--worlds", "15"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "mapping in a U-shaped trap: success" in r.stdout and "gru DAgger" in r.stdout
