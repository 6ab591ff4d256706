"""Bad arguments to the public library: each is one of gridnav's errors naming the argument,
never a crash, a hang, a bare Python error or garbage (issue 25's library cases)."""

import gymnasium as gym
import numpy as np
import pytest

import gridnav  # noqa: F401  (registers the environments)
import physics
from gridnav import ConfigError, GridWorld, astar, distance_field, generate_world, grid_sensors, optimal_moves
from gridnav.dataset import generate_dataset, rebuild_world, write_dataset
from gridnav.envs import GRID_ENV_ID, PHYSICS_ENV_ID
from gridnav.world import WorldConfig

OPEN = np.zeros((5, 5), bool)


@pytest.mark.parametrize("call, field", [
    (lambda: optimal_moves(OPEN, (2, 2), dist=np.zeros(3)), "dist"),
    (lambda: optimal_moves(np.zeros((6000, 6000), bool), (2, 2), dist=np.zeros(3)), "dist"),  # was SIGSEGV
    (lambda: optimal_moves(OPEN, (2, 2), dist="far"), "dist"),
    (lambda: astar(np.zeros(5, bool), (0, 0), (1, 1)), "occupancy"),
    (lambda: astar("abc", (0, 0), (1, 1)), "occupancy"),
    (lambda: astar(np.zeros((0, 4), bool), (0, 0), (1, 1)), "occupancy"),
    (lambda: astar(OPEN, (9, 9), (1, 1)), "start"),
    (lambda: astar(OPEN, (1,), (1, 1)), "start"),
    (lambda: astar(OPEN, (0, 0), (1.5, 1)), "goal"),
    (lambda: astar(OPEN, (0, 0), (True, 1)), "goal"),
    (lambda: distance_field(np.zeros((2, 5, 5), bool), (0, 0)), "occupancy"),
    (lambda: grid_sensors(OPEN, [[0.5, 1.0]]), "positions"),
    (lambda: grid_sensors(OPEN, [[7, 1]]), "positions"),
    (lambda: grid_sensors(OPEN, [[1, 2, 3]]), "positions"),
    (lambda: grid_sensors(np.zeros(5, bool), [[0, 0]]), "occupancy"),
    (lambda: generate_world(WorldConfig(), 5), "rng"),
    (lambda: generate_world({"size": 20}, np.random.default_rng(0)), "config"),
    (lambda: generate_dataset({"runs": 3}), "config"),
    (lambda: rebuild_world(None, 0), "config"),
    (lambda: WorldConfig(max_attempts=10**9), "max_attempts"),
    (lambda: GridWorld(np.zeros((3, 3)), (0, 0), (5, 5)), "goal"),
    (lambda: GridWorld(np.ones((3, 3), bool), (0, 0), (1, 1)), "start"),
    (lambda: GridWorld(np.zeros(3, bool), (0, 0), (1, 1)), "occupancy"),
])
def test_a_bad_argument_is_a_config_error_naming_it(call, field):
    with pytest.raises(ConfigError) as info:
        call()
    assert info.value.field == field
    assert len(str(info.value).splitlines()) == 1


def test_a_bad_dataset_config_writes_nothing(tmp_path):
    with pytest.raises(ConfigError, match="DatasetConfig"):
        write_dataset({"runs": 3}, tmp_path / "d.parquet")
    assert list(tmp_path.iterdir()) == []


def test_a_world_is_checked_once_and_kept_as_a_bool_array():
    w = GridWorld(np.array([[0, 0], [0, 0]]), (np.int64(0), 0), (1, 1))
    assert w.occupancy.dtype == np.bool_ and w.start == (0, 0) and type(w.start[0]) is int


@pytest.mark.parametrize("bad", [3.5, "3", True, 8, -1, [1, 2], np.float64(2.0), None])
@pytest.mark.parametrize("env_id", [GRID_ENV_ID, PHYSICS_ENV_ID])
def test_an_env_refuses_an_action_outside_its_space(env_id, bad):
    env = gym.make(env_id, size=6, min_distance=2.0).unwrapped
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="action"):
        env.step(bad)
    for good in (3, np.int64(3), np.array(3), np.array([3])):  # what RL libraries hand an env
        env.reset(seed=0)
        env.step(good)


@pytest.mark.parametrize("env_id", [GRID_ENV_ID, PHYSICS_ENV_ID])
def test_reset_options_are_a_dict_with_a_grid_world(env_id):
    env = gym.make(env_id, size=6, min_distance=2.0).unwrapped
    with pytest.raises(ConfigError, match="options"):
        env.reset(options="x")
    with pytest.raises(ConfigError, match="world"):
        env.reset(options={"world": "a map"})


def test_the_vector_env_refuses_fractional_actions():
    venv = gym.make_vec(GRID_ENV_ID, 3, vectorization_mode="vector_entry_point", size=6, min_distance=2.0)
    venv.reset(seed=0)
    with pytest.raises(ConfigError, match="actions"):
        venv.step(np.array([0.5, 1.9, -0.3]))  # were moves 0, 1, 0
    with pytest.raises(ConfigError, match="actions"):
        venv.step(np.array([0, 1]))
    venv.step(np.array([0, 1, 2]))


def test_a_physics_command_and_control_period_are_bounded():
    w = GridWorld.from_ascii("S...\n....\n...G\n")
    pw = physics.PhysicsWorld(w)
    with pytest.raises(ConfigError, match="seconds"):
        pw.drive((1.0, 0.0), 1e9)
    with pytest.raises(ConfigError, match="dt"):
        physics.PhysicsConfig(dt=1e-300)
    x0 = pw.position[0]
    pw.drive((1.0, 0.0), 0.5)  # within the bounds: the agent moves east
    assert pw.position[0] > x0 + 0.1


@pytest.mark.parametrize("env_id", [GRID_ENV_ID, PHYSICS_ENV_ID])
def test_a_step_before_reset_is_refused(env_id):
    from gridnav.errors import ResetNeeded

    env = gym.make(env_id, size=6, min_distance=2.0).unwrapped
    with pytest.raises(ResetNeeded, match="reset"):
        env.step(0)
    venv = gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", size=6, min_distance=2.0)
    with pytest.raises(ResetNeeded, match="reset"):
        venv.step(np.array([0, 1]))  # it stepped the zero-initialised envs
    venv.reset(seed=0)
    venv.step(np.array([0, 1]))


def test_random_arrays_and_arguments_work_or_raise_gridnavs_errors():
    """tests/library_properties.py (Hypothesis, 300 examples per property over the top-level
    API) in a child process: a segfault or hang of compiled code fails this test instead of
    killing the runner; any error other than gridnav's fails the property."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(root / "tests" / "library_properties.py"), "300"], cwd=root,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (r.returncode, r.stdout[-3000:], r.stderr[-3000:])
    assert r.stdout.startswith("ok: 300 examples per property")


@pytest.mark.parametrize("make, field", [
    (lambda: gym.make(GRID_ENV_ID, num_worlds=10**7), "num_worlds"),  # its tables: 168 GB
    (lambda: gym.make_vec(GRID_ENV_ID, 10**7), "num_envs"),
    (lambda: gym.make(GRID_ENV_ID, size=1000, num_worlds=1000), "num_worlds"),
])
def test_env_sizes_are_bounded_by_the_memory_their_tables_take(make, field):
    with pytest.raises(ConfigError, match=field):
        make()
