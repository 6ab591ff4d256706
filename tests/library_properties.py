"""Hypothesis properties of gridnav's public library functions (its top-level API), run as a script in a child
process by tests/test_library_input.py (so that a crash of compiled code is a failed exit
status, not a dead test runner): each call on random arrays and arguments either works or
raises one of gridnav's errors (``gridnav.GridnavError``); anything else fails the property.

    python tests/library_properties.py [max_examples]
"""

from __future__ import annotations

import sys

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gridnav
from gridnav import (DatasetConfig, GridnavError, GridWorld, WorldConfig, astar, distance_field, generate_dataset,
                     generate_world, grid_sensors, optimal_moves, rebuild_world)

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


if __name__ == "__main__":
    for prop in (search, moves_with_a_given_field, sensors, worlds, world_generation, datasets,
                 bad_types_for_configs):
        prop()
    print(f"ok: {EXAMPLES} examples per property, gridnav {gridnav.__version__}")
