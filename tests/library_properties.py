"""Hypothesis properties of gridnav's public library functions (the top-level API, every public
function of gridnav.maps and gridnav.evaluate) and of every registered environment (the
constructors, ``reset`` and ``step`` of the scalar envs made by ``gymnasium.make`` and of the
vector envs made by ``gymnasium.make_vec``), run as a script in a child process by
tests/test_library_input.py (so that a crash of compiled code, numba's or pymunk's, is a failed
exit status, not a dead test runner): each call on random arrays and arguments either works or
raises one of gridnav's errors (``gridnav.GridnavError``); anything else fails the property.

    python tests/library_properties.py [max_examples]

The environment properties run half of ``max_examples`` each (their calls cost the most).
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sklearn.dummy import DummyClassifier

import gridnav
import physics
from gridnav import (DatasetConfig, GridnavError, GridWorld, WorldConfig, astar, distance_field, generate_dataset,
                     generate_world, grid_sensors, optimal_moves, rebuild_world)
from gridnav import evaluate as ev
from gridnav import maps
from gridnav.envs import CONTINUOUS_ENV_ID, GRID_ENV_ID, PHYSICS_ENV_ID
from gridnav.envs.config import OBSERVATIONS
from gridnav.features import FEATURE_SETS
from gridnav.parallel import InProcess

EXAMPLES = int(sys.argv[1]) if len(sys.argv) > 1 else 150

# anything a caller might pass: numbers of every kind, strings, None, nested lists
scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=True),
                    st.text(max_size=5), st.binary(max_size=5))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4) | st.tuples(inner, inner), max_leaves=8)


@st.composite
def arrays(draw):
    """Arrays of any small shape and a dtype among bool, ints, floats (NaN and inf included)."""
    shape = tuple(draw(st.lists(st.integers(0, 7), min_size=0, max_size=3)))
    kind = draw(st.sampled_from(["bool", "int64", "uint8", "float64", "float32", "object"]))
    n = int(np.prod(shape)) if shape else 1
    if kind == "bool":
        data = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    elif kind == "object":
        data = draw(st.lists(scalars, min_size=n, max_size=n))
    elif kind.startswith("float"):
        data = draw(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=n, max_size=n))
    else:
        data = draw(st.lists(st.integers(-3, 300), min_size=n, max_size=n))
    a = np.empty(n, dtype=object)
    a[:] = data
    try:
        return a.astype(kind).reshape(shape)
    except (OverflowError, ValueError, TypeError):
        return a.reshape(shape)


grids = st.one_of(arrays(), values)
cells = st.one_of(values, st.tuples(st.integers(-3, 9), st.integers(-3, 9)), arrays())
rules = st.one_of(st.sampled_from(["free", "no-corner-cut"]), values)


def either_works_or_gridnav_error(fn, *args, **kwargs):
    try:
        fn(*args, **kwargs)
    except GridnavError:
        pass


common = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None,
                  derandomize=True)


@common
@given(grids, cells, cells, rules)
def search(occ, a, b, rule):
    either_works_or_gridnav_error(astar, occ, a, b, rule)
    either_works_or_gridnav_error(distance_field, occ, a, rule)
    either_works_or_gridnav_error(optimal_moves, occ, a, rule)


@common
@given(grids, cells, st.one_of(grids, st.none()), rules)
def moves_with_a_given_field(occ, goal, dist, rule):
    either_works_or_gridnav_error(optimal_moves, occ, goal, rule, dist=dist)


@common
@given(grids, st.one_of(cells, arrays()), st.one_of(st.sampled_from([8, 16, 32]), values))
def sensors(occ, where, rays):
    either_works_or_gridnav_error(grid_sensors, occ, where, rays)


@common
@given(grids, cells, cells)
def worlds(occ, start, goal):
    either_works_or_gridnav_error(GridWorld, occ, start, goal)


world_fields = st.fixed_dictionaries({}, optional={
    "size": st.one_of(st.integers(-2, 40), values), "obstacle_prob": st.one_of(st.floats(-1, 2), values),
    "wall_count": st.one_of(st.integers(-1, 6), values), "wall_min_len": st.one_of(st.integers(-1, 12), values),
    "wall_max_len": st.one_of(st.integers(-1, 12), values), "min_start_goal_distance": st.one_of(st.floats(-1, 60), values),
    "diagonal": rules, "max_attempts": st.one_of(st.integers(-1, 50), values)})


@common
@given(world_fields, st.one_of(st.integers(0, 2**32), values))
def world_generation(fields, seed):
    def make():
        ok = isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0
        rng = np.random.default_rng(seed) if ok else seed  # a bad one goes to the library as it is
        return generate_world(WorldConfig(**fields), rng)
    either_works_or_gridnav_error(make)


@common
@given(world_fields, st.one_of(st.integers(-1, 6), values), st.one_of(st.integers(-1, 2**64), values),
       st.one_of(st.integers(-2, 3), values))
def datasets(fields, runs, seed, run):
    def make():
        config = DatasetConfig(runs=runs, world=WorldConfig(**fields), seed=seed)
        generate_dataset(config)
        rebuild_world(config, run)
    either_works_or_gridnav_error(make)


@common
@given(values, values)
def bad_types_for_configs(config, run):
    either_works_or_gridnav_error(generate_dataset, config)
    either_works_or_gridnav_error(rebuild_world, config, run)
    either_works_or_gridnav_error(generate_world, WorldConfig(), config)


# ----------------------------------------------------------------------------- any public function

# values no typed argument takes (nor a count that would take long: its integers are negative or
# above 2**64), nested and in arrays of odd dtypes and shapes
wild = st.one_of(st.none(), st.booleans(), st.integers(-2**70, -1), st.integers(2**64, 2**70),
                 st.floats(allow_nan=True), st.text(max_size=5), st.binary(max_size=5))
junk = st.one_of(st.recursive(wild, lambda inner: st.lists(inner, max_size=3) | st.tuples(inner, inner)
                              | st.dictionaries(st.text(max_size=2), inner, max_size=2), max_leaves=6), arrays())


def either(valid):
    """A valid value or junk."""
    return st.one_of(valid, junk)


def mostly(valid):
    """A valid value three times in four, else junk."""
    return st.integers(0, 3).flatmap(lambda k: junk if k == 0 else valid)


def public_callables(module) -> list:
    """The functions and classes ``module`` defines (not imports) whose name is public, but for
    result types built on a list or dict (their constructor is Python's own)."""
    return [f for name, f in sorted(vars(module).items()) if callable(f) and not name.startswith("_")
            and getattr(f, "__module__", None) == module.__name__
            and not (isinstance(f, type) and issubclass(f, (list, dict)))]


def required_arity(fn) -> tuple[int, int]:
    """(required, all) positional parameters of ``fn``."""
    import inspect

    params = [p for p in inspect.signature(fn).parameters.values()
              if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return sum(p.default is p.empty for p in params), len(params)


CALLABLES = public_callables(maps) + public_callables(ev)


@common
@given(st.sampled_from(CALLABLES), st.data())
def any_public_function(fn, data):
    """Every public function and class of gridnav.maps and gridnav.evaluate, called with junk
    for as many of its positional parameters as it takes (the required ones at least)."""
    lo, hi = required_arity(fn)
    args = data.draw(st.lists(junk, min_size=lo, max_size=hi))
    either_works_or_gridnav_error(fn, *args)


# ----------------------------------------------------------------------------- gridnav.maps

MAP_CELLS = ".@GSTWO#*x \t"
numbers = st.one_of(st.integers(-2, 9).map(str), st.sampled_from(["nan", "inf", "1e400", "x", "", "-0"]),
                    st.floats().map(repr))


@st.composite
def map_files(draw) -> tuple[str, bytes, bytes]:
    """(suffix, content, image): a file in the shape of a format load_map or load_scenarios reads,
    its fields random, or random bytes; ``image`` the PGM a ROS YAML may name (img.pgm)."""
    kind = draw(st.sampled_from(["movingai", "scen", "ros", "pgm", "ascii", "bytes"]))
    rows = "\n".join(draw(st.lists(st.text(MAP_CELLS, max_size=6), max_size=5)))
    pgm = f"P5\n{draw(numbers)} {draw(numbers)}\n{draw(numbers)}\n".encode() + draw(st.binary(max_size=40))
    if kind == "movingai":
        text = f"type octile\nheight {draw(numbers)}\nwidth {draw(numbers)}\nmap\n{rows}"
        return ".map", text.encode(), pgm
    if kind == "scen":
        lines = ["\t".join(draw(st.lists(numbers, min_size=8, max_size=10))) for _ in range(draw(st.integers(0, 3)))]
        return ".scen", ("version 1\n" + "\n".join(lines)).encode(), pgm
    if kind == "ros":
        keys = draw(st.lists(st.sampled_from(["image", "resolution", "origin", "negate", "occupied_thresh",
                                              "free_thresh", "mode"]), unique=True))
        value = {"image": st.sampled_from(["img.pgm", "none.pgm", "", "/", "img.png"]),
                 "origin": st.sampled_from(["[0, 0, 0]", "[1]", "x", "[nan, 0, 0]", "[]"]),
                 "mode": st.sampled_from(["trinary", "scale", "raw", "x"])}
        text = "\n".join(f"{k}: {draw(value.get(k, numbers))}" for k in keys)
        return draw(st.sampled_from([".yaml", ".yml"])), text.encode(), pgm
    if kind == "pgm":
        return ".pgm", pgm, pgm
    if kind == "ascii":
        return ".txt", rows.encode(), pgm
    suffix = draw(st.sampled_from([".map", ".scen", ".yaml", ".png", ".pgm", ".txt", ""]))
    return suffix, draw(st.binary(max_size=64)), pgm


FILES = tempfile.TemporaryDirectory()


@common
@given(map_files(), either(st.floats(0, 1)), either(st.booleans()))
def map_file_reading(file, threshold, unknown_blocked):
    suffix, content, image = file
    folder = Path(FILES.name)
    (folder / "img.pgm").write_bytes(image)
    path = folder / f"m{suffix}"
    path.write_bytes(content)
    either_works_or_gridnav_error(maps.load_map, path, threshold, unknown_blocked)
    either_works_or_gridnav_error(maps.load_scenarios, path)
    either_works_or_gridnav_error(maps.ros_image, path)
    path.unlink()


OPEN_MAP = maps.GridMap(np.zeros((4, 5), bool), "ascii", Path("open.txt"))
generators = either(st.integers(0, 9).map(np.random.default_rng))


@common
@given(st.one_of(st.none(), grids), rules, generators, either(st.one_of(st.none(), st.floats(0, 6))),
       either(st.integers(0, 5)))
def map_worlds(occ, rule, rng, min_distance, max_attempts):
    def draw():
        gmap = OPEN_MAP if occ is None else maps.GridMap(occ, "ascii", Path("m.txt"))
        maps.occupancy_sha256(gmap.occupancy)
        maps.default_distance(gmap)
        maps.MapSampler(gmap, rule).draw(rng, min_distance, max_attempts)
        maps.draw_world(gmap, rng, rule, min_distance, max_attempts)
    either_works_or_gridnav_error(draw)
    either_works_or_gridnav_error(maps.occupancy_sha256, occ)
    either_works_or_gridnav_error(maps.MapSampler, occ, rule)
    either_works_or_gridnav_error(maps.draw_world, occ, rng)


# ----------------------------------------------------------------------------- gridnav.evaluate

SMALL = WorldConfig(size=5, min_start_goal_distance=2.0)
WORLDS = ev.eval_worlds(SMALL, 2, 0)
MODEL = DummyClassifier(strategy="constant", constant=2).fit(np.zeros((2, 10)), [2, 2])
EPISODES = ev.run_episodes(ev.ExpertPolicy(), WORLDS)
TABLE = ev.episode_table(EPISODES)
policies = either(st.sampled_from([ev.ExpertPolicy(), ev.RandomPolicy(1), ev.ModelPolicy(MODEL, "dist+dir")]))
eval_configs = either(st.builds(ev.EvalConfig, on_collision=st.sampled_from(ev.ON_COLLISION),
                                rays=st.sampled_from([8, 16])))
callbacks = either(st.sampled_from([None, lambda done, total: None]))
small = st.integers(0, 3)
eval_fields = st.fixed_dictionaries({}, optional={
    "backend": either(st.sampled_from(["grid", "physics"])), "diagonal": rules,
    "on_collision": either(st.sampled_from(ev.ON_COLLISION)), "loop_window": either(st.integers(0, 9)),
    "step_cap_factor": either(st.floats(0, 5)), "options": either(st.sampled_from([None, physics.PhysicsConfig()])),
    "rays": either(st.sampled_from([8, 16, 32])), "trace": either(st.booleans())})


@common
@given(eval_fields, either(st.floats(0, 9)), rules, either(st.sampled_from(WORLDS)))
def evaluation_configs(fields, dev, rule, world):
    def build():
        config = ev.EvalConfig(**fields)
        ev.make_backend(world, config)
    either_works_or_gridnav_error(build)
    either_works_or_gridnav_error(ev.deviation_bucket, dev)
    either_works_or_gridnav_error(ev.new_episode, world, rule)
    either_works_or_gridnav_error(ev.loop_window_for, ev.ExpertPolicy(), fields.get("backend"))


@common
@given(policies, either(st.lists(st.sampled_from(WORLDS), max_size=2)), eval_configs, either(st.booleans()),
       callbacks, either(small), either(st.sampled_from([None, InProcess()])), either(small))
def episodes(policy, worlds, config, lockstep, progress, seed, executor, first_index):
    either_works_or_gridnav_error(ev.run_episodes, policy, worlds, config, lockstep, progress, seed, executor,
                                  first_index)


@common
@given(policies, either(st.just(SMALL)), either(st.integers(1, 2)), either(small), eval_configs, callbacks,
       either(st.booleans()), either(st.sampled_from([None, InProcess()])))
def evaluations(policy, world_config, worlds, seed, config, progress, keep, executor):
    either_works_or_gridnav_error(ev.evaluate, policy, world_config, worlds, seed, config, progress, keep, executor)


@st.composite
def tables(draw) -> dict:
    """An episode table with some columns dropped or replaced by junk."""
    t = dict(TABLE)
    for k in draw(st.lists(st.sampled_from(sorted(TABLE)), max_size=2)):
        if draw(st.booleans()):
            del t[k]
        else:
            t[k] = draw(junk)
    return t


cell_lists = st.lists(st.tuples(st.integers(-1, 5), st.integers(-1, 5)), max_size=3)


@common
@given(either(st.lists(st.sampled_from(EPISODES), max_size=3)), either(tables()), either(st.integers(0, 20)),
       either(small), either(cell_lists), cells, cells)
def metrics(episodes, table, n_boot, seed, path, start, goal):
    either_works_or_gridnav_error(ev.episode_table, episodes)
    either_works_or_gridnav_error(ev.summarize, episodes, n_boot, seed)
    either_works_or_gridnav_error(ev.summarize_table, table, n_boot, seed)
    either_works_or_gridnav_error(ev.path_deviation, path, start, goal)


def backends_in(worlds) -> list:
    """A grid backend on each world, its agent on the start."""
    out = [ev.make_backend(w, ev.EvalConfig()) for w in worlds]
    for b, w in zip(out, worlds):
        b.reset(w.start)
    return out


@common
@given(either(st.lists(st.sampled_from(WORLDS), max_size=2).map(backends_in)), either(cell_lists),
       either(st.sampled_from([8, 16])), either(small), either(small), either(small),
       either(st.sampled_from([None, *FEATURE_SETS])))
def evaluation_parts(backends, goals, rays, seed, index, n, feature_set):
    either_works_or_gridnav_error(ev.observe, backends, goals, rays)
    either_works_or_gridnav_error(ev.eval_rng, seed, index)
    either_works_or_gridnav_error(ev.eval_worlds, SMALL, n, seed)
    either_works_or_gridnav_error(ev.eval_chunk, SMALL, n)
    either_works_or_gridnav_error(lambda: ev.run_episodes(ev.ModelPolicy(MODEL, feature_set), WORLDS[:1]))
    either_works_or_gridnav_error(ev.RandomPolicy, seed)


# ----------------------------------------------------------------------------- environments

ENV_IDS = [GRID_ENV_ID, PHYSICS_ENV_ID, CONTINUOUS_ENV_ID]
env_settings = settings(common, max_examples=max(1, EXAMPLES // 2))
# physics numbers: the valid ones small (a fine dt or a long control period is slow), the rest
# not numbers at all, or out of range
bad_numbers = st.one_of(wild.filter(lambda v: not isinstance(v, float) or not 0 <= v <= 60),
                        st.sampled_from([math.nan, math.inf, -1.0]))
SIX = maps.GridMap(np.zeros((6, 6), bool), "ascii", Path("six.txt"))
# the valid keyword arguments of small envs (their numbers in cheap ranges)
GRID_FIELDS = {
    "size": st.integers(2, 8), "obstacle_prob": st.floats(0, 0.3), "walls": st.integers(0, 2),
    "min_distance": st.floats(1, 4), "diagonal": st.sampled_from(["free", "no-corner-cut"]),
    "wall_min_len": st.integers(1, 4), "wall_max_len": st.one_of(st.none(), st.integers(1, 5)),
    "features": st.sampled_from(OBSERVATIONS), "patch_size": st.sampled_from([3, 5]),
    "arrival_reward": st.floats(-2, 2), "collision_penalty": st.floats(0, 2), "step_cost": st.floats(0, 0.1),
    "shaping_gamma": st.one_of(st.none(), st.floats(0, 1)), "shaping_scale": st.floats(0, 1),
    "end_on_collision": st.booleans(), "max_steps": st.one_of(st.none(), st.integers(1, 9)),
    "num_worlds": st.integers(0, 3), "world_seed": st.integers(0, 2**63), "rays": st.sampled_from([8, 16, 32]),
    "map": st.sampled_from([None, SIX]), "render_mode": st.sampled_from([None, "rgb_array"])}
PHYSICS_FIELDS = {
    "physics": st.one_of(st.none(), st.just(physics.PhysicsConfig()), st.fixed_dictionaries({}, optional={
        "agent_radius": st.floats(0.1, 0.45), "dt": st.floats(0.05, 0.2), "sensor_noise_std": st.floats(0, 0.2)})),
    "control_period": st.floats(0.05, 0.3), "goal_radius": st.floats(0.1, 1), "progress_scale": st.floats(0, 2),
    "observe_velocity": st.booleans()}
# junk for a field: a physics number's junk is never a valid number (a valid one may be slow)
FIELD_JUNK = {"physics": st.one_of(junk, st.fixed_dictionaries({}, optional={
    "agent_radius": bad_numbers, "dt": bad_numbers, "bogus": junk})), "control_period": bad_numbers,
    "render_mode": st.sampled_from(["x", "ansi", ""])}  # gymnasium.make reads render_mode itself, as a string


@st.composite
def env_kwargs(draw, env_id: str) -> dict:
    """Valid keyword arguments of a small env of ``env_id``, then (one time in three) one of them,
    or an unknown one, replaced by junk."""
    fields = {**GRID_FIELDS, **(PHYSICS_FIELDS if env_id != GRID_ENV_ID else {})}
    kwargs = {"size": 6, "min_distance": 2.0, **draw(st.fixed_dictionaries({}, optional=fields))}
    if draw(st.integers(0, 2)) == 0:
        key = draw(st.sampled_from([*fields, "bogus"]))
        kwargs[key] = draw(FIELD_JUNK.get(key, junk))
    return kwargs


@env_settings
@given(st.sampled_from(ENV_IDS).flatmap(lambda e: st.tuples(st.just(e), env_kwargs(e))), st.booleans(),
       mostly(st.integers(1, 3)), mostly(st.one_of(st.none(), st.integers(1, 9))))
def environments(env_kw, vector, num_envs, max_episode_steps):
    """Keyword arguments to an env's constructor (valid ones, or with one bad), then a reset and a
    few steps."""
    env_id, kwargs = env_kw

    def run():
        if vector:
            env = gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point",
                               max_episode_steps=max_episode_steps, **kwargs)
        else:
            env = gym.make(env_id, **kwargs).unwrapped
        env.action_space.seed(0)
        env.reset(seed=0)
        for _ in range(3):
            env.step(env.action_space.sample())
        env.render()
        env.close()
    either_works_or_gridnav_error(run)


_ENVS: dict = {}


def env_of(env_id: str, vector: bool):
    """A small env of ``env_id`` (a vector one of 2 envs), made once."""
    key = (env_id, vector)
    if key not in _ENVS:
        kw = {"size": 6, "min_distance": 2.0}
        _ENVS[key] = (gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", **kw) if vector
                      else gym.make(env_id, **kw).unwrapped)
    return _ENVS[key]


ENV_WORLDS = [ev.eval_worlds(WorldConfig(size=6, min_start_goal_distance=2.0), 1, 0)[0], WORLDS[0]]  # 6x6, 5x5
reset_options = either(st.one_of(st.none(), st.fixed_dictionaries({}, optional={
    "world": either(st.sampled_from(ENV_WORLDS)), "noise": either(st.tuples(small, small)),
    "reset_mask": either(st.lists(st.booleans(), min_size=2, max_size=2).map(np.array)), "bogus": junk})))
seeds = either(st.one_of(st.none(), st.integers(0, 2**70), st.lists(st.one_of(st.none(), small), max_size=3)))


@env_settings
@given(st.sampled_from(ENV_IDS), st.booleans(), seeds, reset_options)
def env_resets(env_id, vector, seed, options):
    env = env_of(env_id, vector)
    either_works_or_gridnav_error(env.reset, seed=seed, options=options)
    either_works_or_gridnav_error(env.step, env.action_space.sample())


actions = either(st.one_of(st.integers(0, 7), st.lists(st.integers(0, 7), min_size=2, max_size=2).map(np.array),
                           st.lists(st.floats(-1, 1), min_size=2, max_size=4).map(np.array),
                           st.lists(st.floats(-1, 1), min_size=2, max_size=4).map(lambda a: np.array(a, np.float32))))


@env_settings
@given(st.sampled_from(ENV_IDS), st.booleans(), st.lists(actions, min_size=1, max_size=5))
def env_steps(env_id, vector, moves):
    """A few steps, each action valid or not; a refused one leaves the env as it was."""
    env = env_of(env_id, vector)
    env.reset(seed=0)
    for a in moves:
        either_works_or_gridnav_error(env.step, a)
    if env_id == GRID_ENV_ID and not vector:
        env.action_masks()


if __name__ == "__main__":
    import traceback

    failed = []
    for prop in (search, moves_with_a_given_field, sensors, worlds, world_generation, datasets,
                 bad_types_for_configs, any_public_function, map_file_reading, map_worlds, evaluation_configs,
                 episodes, evaluations, metrics, evaluation_parts, environments, env_resets, env_steps):
        try:
            prop()
        except Exception:  # a failed property: reported, and the others still run
            failed.append(prop.__name__)
            traceback.print_exc()
    FILES.cleanup()
    if failed:
        sys.exit(f"failed: {', '.join(failed)}")
    print(f"ok: {EXAMPLES} examples per property, gridnav {gridnav.__version__}")
