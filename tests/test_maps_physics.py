"""Real maps in physics and in the environments: `gridnav evaluate --map --backend physics`
(merged-rectangle geometry, --agent-radius-m on a ROS map), `gridnav fidelity --map` of any map
format, the Gymnasium envs' ``map=``, and examples/real_maps.py. Real pymunk throughout."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from PIL import Image

import gridnav  # noqa: F401  (registers the environments)
import physics
from gridnav.app.cli import main
from gridnav.errors import ConfigError
from gridnav.maps import load_map, load_scenarios
from gridnav.world import GridWorld

ROOT = Path(__file__).resolve().parents[1]

# 12 columns x 6 rows, a wall with a gap and a few obstacles; row 0 is the top (north)
MAP = ("type octile\nheight 6\nwidth 12\nmap\n"
       "............\n"
       ".....@......\n"
       ".@...@...T..\n"
       ".....@......\n"
       "..@..@..@@..\n"
       "............\n")
# file (x, row) pairs; lengths worked under no-corner-cut (cost 1 and sqrt 2)
SCEN = ("version 1\n"
        "0\tm.map\t12\t6\t0\t0\t11\t0\t11.00000000\n"
        "0\tm.map\t12\t6\t0\t3\t11\t3\t{:.8f}\n")


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _scen_file(tmp_path) -> tuple[Path, Path]:
    m = tmp_path / "m.map"
    m.write_text(MAP)
    from gridnav.expert import astar_with_cost

    occ = load_map(m).occupancy
    _, cost = astar_with_cost(occ, (0, 6 - 1 - 3), (11, 6 - 1 - 3), "no-corner-cut")
    s = tmp_path / "m.map.scen"
    s.write_text(SCEN.format(cost))
    return m, s


def _ros_map(tmp_path, resolution=0.05) -> Path:
    """A 16 x 12 ROS map: walls along the top and bottom rows, a short wall in the middle."""
    px = np.full((12, 16), 254, dtype=np.uint8)
    px[0, :] = px[-1, :] = 0
    px[4:9, 7] = 0
    Image.fromarray(px).save(tmp_path / "r.pgm")
    y = tmp_path / "r.yaml"
    y.write_text(f"image: r.pgm\nresolution: {resolution}\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                 "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return y


# ----------------------------------------------------------------------------- evaluate --backend physics

def test_the_expert_in_physics_on_a_rectangular_map_and_its_scenarios(tmp_path, capsys):
    m, s = _scen_file(tmp_path)
    out = tmp_path / "e.json"
    rc, stdout, _ = _run(capsys, "evaluate", "--policy", "expert", "--map", m, "--scen", s, "--backend", "physics",
                         "--json", out)
    assert rc == 0
    r = json.loads(out.read_text())
    assert (r["backend"], r["diagonal"], r["episodes"]) == ("physics", "no-corner-cut", 2)
    assert r["success_rate"] == 1.0 and r["collision_rate"] == 0.0 and r["spl"] == pytest.approx(1.0)
    assert r["reference_mismatches"] == 0
    assert "expert (physics) on m.map" in stdout and "12 x 6 cells (physics" in stdout
    assert r["agent_radius"] == physics.PhysicsConfig().agent_radius


def test_a_map_in_physics_is_merged_rectangles_and_the_episodes_really_move_the_body(tmp_path):
    from gridnav.evaluate import EvalConfig, ExpertPolicy, run_episodes

    m, s = _scen_file(tmp_path)
    gmap = load_map(m)
    sc = load_scenarios(s)
    world = GridWorld(gmap.occupancy, sc[1].start, sc[1].goal)
    pw = physics.PhysicsWorld(world)
    assert len(pw.obstacles) == len(physics.merged_rectangles(gmap.occupancy)) < int(gmap.occupancy.sum())
    covered = np.zeros_like(gmap.occupancy)
    for x0, y0, x1, y1 in pw.rectangles:
        covered[y0:y1, x0:x1] = True
    np.testing.assert_array_equal(covered, gmap.occupancy)
    ep = run_episodes(ExpertPolicy(), [world], EvalConfig(backend="physics", diagonal="no-corner-cut"))[0]
    assert ep.success and ep.steps == ep.optimal_moves
    assert sum(ep.sim_time) > 0 and all(len(t) > 1 for t in ep.trajectory)  # pymunk drove every move
    end = ep.positions[-1]
    assert abs(end[0] - sc[1].goal[0] - 0.5) < 0.05 and abs(end[1] - sc[1].goal[1] - 0.5) < 0.05


@pytest.mark.parametrize("metres, cells", [(0.015, 0.3), (0.024, 0.48)])
def test_agent_radius_in_metres_on_a_ros_map(tmp_path, capsys, metres, cells):
    y = _ros_map(tmp_path)
    out = tmp_path / "e.json"
    rc, stdout, _ = _run(capsys, "evaluate", "--policy", "expert", "--map", y, "--backend", "physics", "--worlds", 3,
                         "--agent-radius-m", metres, "--json", out)
    assert rc == 0
    r = json.loads(out.read_text())
    assert r["agent_radius"] == pytest.approx(cells, rel=1e-12)
    assert f"agent radius {cells:g} cells" in stdout
    assert r["episodes"] == 3 and r["success_rate"] == 1.0


BAD = [
    ("movingai", ["--agent-radius-m", "0.1"], "without a resolution"),
    ("ros", ["--agent-radius-m", "3.3"], "66 cells at 0.05 m per cell"),    # over the inflation's bound
    ("ros", ["--agent-radius-m", "0.001"], "(0.03, 64] cells"),  # under the collision slop
    ("ros", ["--agent-radius-m", "-1"], "--agent-radius-m"),
    (None, ["--agent-radius-m", "0.015"], "only with --map"),
    ("ros", ["--backend", "pymunk"], "backend"),
]


@pytest.mark.parametrize("kind, extra, words", BAD, ids=[" ".join(map(str, (k, *e))) for k, e, _ in BAD])
def test_bad_map_physics_combinations_are_one_line_and_exit_2(tmp_path, capsys, kind, extra, words):
    where = {"ros": lambda: _ros_map(tmp_path), "movingai": lambda: _scen_file(tmp_path)[0]}
    argv = ["evaluate", "--policy", "expert", "--worlds", 2]
    if kind is not None:
        argv += ["--map", where[kind]()]
    if "--backend" not in extra:
        argv += ["--backend", "physics"]
    rc, stdout, stderr = _run(capsys, *argv, *extra)
    assert rc == 2 and stdout == ""
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("gridnav: error:") and words in lines[0], stderr
    assert "Traceback" not in stderr


# ----------------------------------------------------------------------------- fidelity --map

def test_fidelity_takes_a_movingai_map_and_draws_its_start_and_goal_by_the_seed(tmp_path, capsys):
    m, _ = _scen_file(tmp_path)
    runs = {}
    for seed in (1, 1, 2):
        out = tmp_path / f"f{len(runs)}"
        rc, stdout, stderr = _run(capsys, "fidelity", "--map", m, "--seed", seed, "--closed-loop-worlds", 0,
                                  "--out", out, "--json", tmp_path / f"f{len(runs)}.json")
        assert rc == 0, stderr
        assert f"map {m}: 1 runs" in stdout
        runs[len(runs)] = json.loads((tmp_path / f"f{len(runs)}.json").read_text())
    assert runs[0]["source"]["size"] == [12, 6]
    assert runs[0]["states"] == runs[1]["states"] and runs[0]["labels"] == runs[1]["labels"]  # same seed, same world
    assert runs[0]["expert_completion"]["no-corner-cut"] == 1.0


def test_fidelity_keeps_ascii_maps_with_s_and_g_and_refuses_half_of_them(tmp_path, capsys):
    a = tmp_path / "a.txt"
    a.write_text("#######\n#S....#\n#..#..#\n#....G#\n#######\n")
    rc, stdout, _ = _run(capsys, "fidelity", "--map", a, "--closed-loop-worlds", 0, "--out", tmp_path / "a",
                         "--json", tmp_path / "a.json")
    assert rc == 0
    r = json.loads((tmp_path / "a.json").read_text())
    assert r["states"] == 4  # S (1, 3) to G (5, 1) under free: 4 moves, 4 labelled states
    b = tmp_path / "b.txt"
    b.write_text("#######\n#S....#\n#.....#\n#######\n")
    rc, stdout, stderr = _run(capsys, "fidelity", "--map", b, "--closed-loop-worlds", 0, "--out", tmp_path / "b")
    assert rc == 2 and len(stderr.splitlines()) == 1 and "exactly one G" in stderr
    c = tmp_path / "c.txt"
    c.write_text("#######\n#.....#\n#.#...#\n#######\n")  # neither S nor G: drawn by the seed
    rc, stdout, stderr = _run(capsys, "fidelity", "--map", c, "--seed", 3, "--closed-loop-worlds", 0,
                              "--out", tmp_path / "c")
    assert rc == 0 and "1 runs" in stdout, stderr


# ----------------------------------------------------------------------------- environments

SCALAR = ["gridnav/GridNav-v0", "gridnav/PhysicsNav-v0", "gridnav/PhysicsNavContinuous-v0"]


def _free(occ, cell) -> bool:
    x, y = cell
    return 0 <= y < occ.shape[0] and 0 <= x < occ.shape[1] and not occ[y, x]


@pytest.mark.parametrize("env_id", SCALAR)
def test_scalar_envs_on_a_map_reset_to_free_start_goal_pairs_of_that_map(tmp_path, env_id):
    m, _ = _scen_file(tmp_path)
    gmap = load_map(m)
    for given in (m, str(m), gmap):
        env = gym.make(env_id, map=given, min_distance=3.0)
        check_env(env.unwrapped, skip_render_check=True)
        pairs = set()
        for seed in range(8):
            env.reset(seed=seed)
            w = env.unwrapped.world
            np.testing.assert_array_equal(w.occupancy, gmap.occupancy)
            assert _free(gmap.occupancy, w.start) and _free(gmap.occupancy, w.goal)
            assert np.hypot(w.start[0] - w.goal[0], w.start[1] - w.goal[1]) >= 3.0
            pairs.add((w.start, w.goal))
        assert len(pairs) > 4  # drawn, not fixed
        env.close()


@pytest.mark.parametrize("env_id", SCALAR)
def test_same_seed_same_episode_on_a_map(tmp_path, env_id):
    m, _ = _scen_file(tmp_path)

    def episode(seed):
        env = gym.make(env_id, map=m, min_distance=3.0)
        obs, _ = env.reset(seed=seed)
        trace = [obs]
        rng = np.random.default_rng(0)
        for _ in range(6):
            a = env.action_space.sample() if env_id.endswith("Continuous-v0") else int(rng.integers(8))
            obs, r, term, trunc, _ = env.step(a if not env_id.endswith("Continuous-v0") else np.array([0.5, -0.3]))
            trace.append(np.r_[obs, r])
            if term or trunc:
                break
        w = env.unwrapped.world
        return w.start, w.goal, trace

    a, b, c = episode(5), episode(5), episode(6)
    assert a[:2] == b[:2] and all(np.array_equal(x, y) for x, y in zip(a[2], b[2])) and len(a[2]) == len(b[2])
    assert a[:2] != c[:2]


def test_a_map_env_plays_the_maps_worlds_with_rectangular_tables(tmp_path):
    m, _ = _scen_file(tmp_path)
    env = gym.make("gridnav/GridNav-v0", map=m, min_distance=3.0, num_worlds=4).unwrapped
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and env.config.shape == (6, 12) and env.config.step_limit == 48
    x, y = env.cell
    from gridnav.sensors import grid_sensors

    np.testing.assert_array_equal(obs[:8], grid_sensors(env.world.occupancy, np.array([[x, y]]))[0])
    assert env.world_index in range(4)
    with pytest.raises(ConfigError, match="rows x"):
        env.reset(options={"world": GridWorld(np.zeros((20, 20), bool), (0, 0), (5, 5))})


@pytest.mark.parametrize("env_id", ["gridnav/GridNav-v0", "gridnav/PhysicsNav-v0"])
def test_vector_envs_refuse_a_map_naming_the_keyword(tmp_path, env_id):
    m, _ = _scen_file(tmp_path)
    with pytest.raises(ConfigError, match=r"^map: .*vector environment"):
        gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", map=m)
    sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", map=m, min_distance=3.0)
    obs, _ = sync.reset(seed=0)
    assert obs.shape[0] == 2
    sync.close()


def test_a_bad_map_keyword_is_a_config_or_map_error(tmp_path):
    from gridnav.errors import MapError

    with pytest.raises(ConfigError, match="^map:"):
        gym.make("gridnav/GridNav-v0", map=3)
    with pytest.raises(MapError):
        gym.make("gridnav/GridNav-v0", map=tmp_path / "missing.map")


# ----------------------------------------------------------------------------- the example

def test_real_maps_example_runs_headless_with_tiny_settings():
    r = subprocess.run([sys.executable, "examples/real_maps.py", "--grid", "3", "--physics", "1"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("arena.map: 49 x 49 cells") and len(lines) == 5
    rows = {tuple(ln.split()[:2]): ln.split() for ln in lines[2:]}
    assert set(rows) == {("expert", "grid"), ("mapping", "grid"), ("expert", "physics")}
    assert rows[("expert", "physics")][3] == "1.000" and rows[("expert", "grid")][6] == "3/3"


def test_fidelity_of_a_map_dataset_takes_its_map_beside_data(tmp_path, capsys):
    arena = ROOT / "tests" / "data" / "movingai" / "arena.map"
    d = tmp_path / "d.parquet"
    assert _run(capsys, "generate", "--map", arena, "--runs", 8, "--out", d)[0] == 0
    rc, _, err = _run(capsys, "fidelity", "--data", d, "--out", tmp_path / "r0", "--closed-loop-worlds", 0)
    assert rc == 2 and "give that map (the CLI: --map" in err
    rc, out, err = _run(capsys, "fidelity", "--data", d, "--map", arena, "--out", tmp_path / "r", "--closed-loop-worlds", 0)
    assert rc == 0 and (tmp_path / "r" / "report.md").is_file(), err
    other = tmp_path / "other.map"
    other.write_text("type octile\nheight 3\nwidth 4\nmap\n....\n....\n....\n")
    rc, _, err = _run(capsys, "fidelity", "--data", d, "--map", other, "--out", tmp_path / "r2", "--closed-loop-worlds", 0)
    assert rc == 2 and err.count("\n") == 1 and not (tmp_path / "r2").exists()
    rc, _, err = _run(capsys, "fidelity", "--out", tmp_path / "r3")
    assert rc == 2 and "one of --preset, --data" in err
