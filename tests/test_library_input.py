"""Bad arguments to the public library and the environments: each is one of gridnav's errors
naming the argument, never a crash, a hang, a bare Python error or garbage."""

import gymnasium as gym
import numpy as np
import pytest

import gridnav  # noqa: F401  (registers the environments)
import physics
from gridnav import ConfigError, GridWorld, astar, distance_field, generate_world, grid_sensors, optimal_moves
from gridnav.dataset import generate_dataset, rebuild_world, write_dataset
from gridnav.envs import CONTINUOUS_ENV_ID, GRID_ENV_ID, PHYSICS_ENV_ID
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
    API, gridnav.maps, gridnav.evaluate, and 150 over each env's constructor, reset and step,
    scalar and vector) in a child process: a segfault or hang of compiled code fails this test
    instead of killing the runner; any error other than gridnav's fails the property."""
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


# ----------------------------------------------------------------------------- gridnav.evaluate

def _evaluation_calls():
    from gridnav import evaluate as ev
    from gridnav.features import feature_matrix

    small = WorldConfig(size=5, min_start_goal_distance=2.0)
    worlds = ev.eval_worlds(small, 2, 0)
    p = ev.ExpertPolicy()
    table = ev.episode_table(ev.run_episodes(p, worlds))
    return [
        (lambda: ev.EvalConfig(trace="no"), "trace"),
        (lambda: ev.EvalConfig(diagonal=np.array(["free", "x"])), "diagonal"),  # was: truth value of an array
        (lambda: ev.evaluate(None, small, 3), "policy"),
        (lambda: ev.evaluate(p, world_config=None, worlds=3), "world_config"),
        (lambda: ev.evaluate(p, small, 3, seed=-1), "seed"),
        (lambda: ev.evaluate(p, small, 3, seed="a"), "seed"),
        (lambda: ev.evaluate(p, small, 3, config=None), "config"),
        (lambda: ev.evaluate(p, small, 3, progress=5), "progress"),  # was: TypeError after the episodes
        (lambda: ev.evaluate(p, small, 3, keep_episodes="yes"), "keep_episodes"),
        (lambda: ev.eval_chunk(small, 2**70), "worlds"),  # evaluate's chunks: it would run for ever
        (lambda: ev.run_episodes(p, None), "worlds"),
        (lambda: ev.run_episodes(p, [worlds[0], "a world"]), "worlds[1]"),
        (lambda: ev.run_episodes(None, worlds), "policy"),
        (lambda: ev.run_episodes(p, worlds, lockstep="no"), "lockstep"),
        (lambda: ev.run_episodes(p, worlds, executor=5), "executor"),
        (lambda: ev.run_episodes(p, worlds, first_index=-1), "first_index"),
        (lambda: ev.eval_rng(-1, 0), "seed"),
        (lambda: ev.eval_rng(0, -1), "index"),
        (lambda: ev.eval_worlds(small, "2", 0), "n"),
        (lambda: ev.eval_chunk(None, 5), "world_config"),
        (lambda: ev.make_backend(None, ev.EvalConfig()), "world"),
        (lambda: ev.make_backend(worlds[0], ev.EvalConfig(), seed=-1), "seed"),
        (lambda: ev.loop_window_for(p, None), "config"),
        (lambda: ev.new_episode(None, "free"), "world"),
        (lambda: ev.path_deviation([], (0, 0), (1, 1)), "path"),  # was: zero-size array to maximum
        (lambda: ev.path_deviation([[0, 0]], "ab", (1, 1)), "start"),
        (lambda: ev.deviation_bucket("a"), "dev"),
        (lambda: ev.observe([None], [(1, 1)]), "backends[0]"),
        (lambda: ev.episode_table([1]), "episodes[0]"),
        (lambda: ev.summarize_table({}), "t"),
        (lambda: ev.summarize_table({**table, "spl": "x"}), "t['spl']"),
        (lambda: ev.summarize([], seed=-1), "seed"),
        (lambda: ev.RandomPolicy(-1), "seed"),
        (lambda: ev.ModelPolicy(None, "dist+dir"), "model"),
        (lambda: feature_matrix({}, []), "features"),  # was: unhashable list
    ]


@pytest.mark.parametrize("case", range(len(_evaluation_calls())))
def test_a_bad_evaluation_argument_is_a_config_error_naming_it(case):
    call, field = _evaluation_calls()[case]
    with pytest.raises(ConfigError) as info:
        call()
    assert info.value.field == field
    assert len(str(info.value).splitlines()) == 1


def test_a_model_policy_on_egomap_features_needs_the_map_columns():
    from gridnav.errors import DatasetError
    from gridnav.evaluate import ModelPolicy, eval_worlds, run_episodes
    from sklearn.dummy import DummyClassifier

    model = DummyClassifier(strategy="constant", constant=2).fit(np.zeros((2, 10)), [2, 2])
    with pytest.raises(DatasetError, match="map_free_0"):  # was: KeyError
        run_episodes(ModelPolicy(model, "egomap"), eval_worlds(WorldConfig(size=5, min_start_goal_distance=2.0), 1, 0))


def test_a_huge_integer_for_a_number_is_a_config_error():
    with pytest.raises(ConfigError, match="obstacle_prob"):  # was: OverflowError in float()
        WorldConfig(obstacle_prob=10**400)


# ----------------------------------------------------------------------------- environments

ALL_ENV_IDS = [GRID_ENV_ID, PHYSICS_ENV_ID, CONTINUOUS_ENV_ID]
SMALL_ENV = {"size": 6, "min_distance": 2.0}


def _vec(env_id, n=2, **kw):
    return gym.make_vec(env_id, n, vectorization_mode="vector_entry_point", **SMALL_ENV, **kw)


@pytest.mark.parametrize("make, field", [
    (lambda: gym.make(GRID_ENV_ID, bogus=1), "bogus"),  # was: TypeError (the physics envs said ConfigError)
    (lambda: _vec(GRID_ENV_ID, bogus=1), "bogus"),
    (lambda: gym.make(GRID_ENV_ID, physics={}), "physics"),
    (lambda: _vec(GRID_ENV_ID, render_mode="human"), "render_mode"),  # was: accepted
    (lambda: gym.make(GRID_ENV_ID, rays=None), "rays"),  # was: TypeError in max_worlds
    (lambda: gym.make(GRID_ENV_ID, features="egomap"), "features"),  # was: KeyError at reset
    (lambda: gym.make(GRID_ENV_ID, features=np.array(["dist"])), "features"),  # was: accepted, then unhashable
    (lambda: gym.make(PHYSICS_ENV_ID, physics={1: 2, "a": 3}), "physics"),  # was: TypeError sorting its keys
])
def test_a_bad_env_keyword_is_a_config_error_naming_it(make, field):
    with pytest.raises(ConfigError) as info:
        make()
    assert info.value.field == field


@pytest.mark.parametrize("env_id", ALL_ENV_IDS)
@pytest.mark.parametrize("vector", [False, True])
@pytest.mark.parametrize("seed, options, field", [
    (-1, None, "seed"), ("a", None, "seed"), (1.5, None, "seed"),  # were gymnasium's errors or TypeError
    (None, {"bogus": 1}, "options"),  # was ignored
])
def test_bad_reset_arguments_are_config_errors(env_id, vector, seed, options, field):
    env = _vec(env_id) if vector else gym.make(env_id, **SMALL_ENV).unwrapped
    with pytest.raises(ConfigError) as info:
        env.reset(seed=seed, options=options)
    assert info.value.field == field
    env.reset(seed=np.int64(3))  # a numpy integer is a seed


@pytest.mark.parametrize("env_id", ALL_ENV_IDS)
@pytest.mark.parametrize("seed, options, field", [
    ([1, 2, 3], None, "seed"),  # two envs; was ValueError
    ([1, "a"], None, "seed"),
    (None, [1], "options"),  # was ignored (the scalar envs refused it)
    (None, {"reset_mask": [1, 2, 3]}, "options['reset_mask']"),  # was IndexError
    (None, {"reset_mask": np.array([1, 0])}, "options['reset_mask']"),  # not bools
    (None, {"world": GridWorld(np.zeros((6, 6), bool), (0, 0), (5, 5))}, "options"),  # was ignored
])
def test_bad_vector_reset_arguments_are_config_errors(env_id, seed, options, field):
    venv = _vec(env_id)
    with pytest.raises(ConfigError) as info:
        venv.reset(seed=seed, options=options)
    assert info.value.field == field
    venv.reset(seed=[4, None], options={"reset_mask": np.array([True, True])})


@pytest.mark.parametrize("env_id", [PHYSICS_ENV_ID, CONTINUOUS_ENV_ID])
@pytest.mark.parametrize("noise, field", [("ab", "options['noise']"), ((-1, 0), "options['noise'] seed"),
                                          ((0, 1.5), "options['noise'] index")])
def test_a_physics_noise_option_is_a_pair_of_integers(env_id, noise, field):
    env = gym.make(env_id, **SMALL_ENV).unwrapped
    with pytest.raises(ConfigError) as info:  # was: ValueError, or 1.5 read as 1
        env.reset(seed=0, options={"noise": noise})
    assert info.value.field == field


def test_the_continuous_env_refuses_a_string_or_bool_action():
    env = gym.make(CONTINUOUS_ENV_ID, **SMALL_ENV).unwrapped
    env.reset(seed=0)
    for bad in ("ab", np.array([True, False]), [[0.1], [0.2, 0.3]]):  # were ValueError, accepted, ValueError
        with pytest.raises(ConfigError, match="action"):
            env.step(bad)
    env.step(np.array([0.5, 0.0], np.float32))


def _after_an_end(env_id):
    """A vector env of 2 whose envs all reset on the next step (max_steps=1)."""
    venv = _vec(env_id, max_steps=1)
    venv.reset(seed=0)
    venv.step(venv.action_space.sample())
    return venv


@pytest.mark.parametrize("env_id, bad", [(e, b) for e in (GRID_ENV_ID, PHYSICS_ENV_ID)
                                         for b in (["1", "2"], np.array([True, False]))]
                         + [(CONTINUOUS_ENV_ID, b) for b in (["1", "2", "3", "4"], np.ones((2, 2), bool))])
def test_a_vector_env_refuses_actions_of_another_type_while_resetting(env_id, bad):
    """The step after an episode's end ignores that env's action, but not its type: strings were
    a DTypePromotionError, bools (and the continuous env's strings of numbers) were accepted."""
    venv = _after_an_end(env_id)
    with pytest.raises(ConfigError, match="actions"):
        venv.step(bad)
    venv.step(venv.action_space.sample())


@pytest.mark.parametrize("env_id", ALL_ENV_IDS)
def test_a_vector_step_before_every_env_was_reset_is_refused(env_id):
    from gridnav.errors import ResetNeeded

    venv = _vec(env_id)
    venv.reset(seed=0, options={"reset_mask": np.array([True, False])})
    with pytest.raises(ResetNeeded, match="reset"):  # was: env 1 stepped from its zeroed state
        venv.step(venv.action_space.sample())
    venv.reset(seed=1, options={"reset_mask": np.array([False, True])})
    venv.step(venv.action_space.sample())


@pytest.mark.parametrize("env_id", ALL_ENV_IDS)
def test_an_error_about_a_big_action_is_one_line(env_id):
    env = gym.make(env_id, **SMALL_ENV).unwrapped
    env.reset(seed=0)
    with pytest.raises(ConfigError) as info:
        env.step(np.zeros((30, 30)))
    assert len(str(info.value).splitlines()) == 1 and "shape (30, 30)" in str(info.value)
