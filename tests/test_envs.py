"""The Gymnasium environments: API conformance, determinism, vector == scalar, rewards, seeds."""

import math
import subprocess
import sys

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import gridnav  # noqa: E402,F401  (registers the environments)
from gridnav.directions import DX, DY  # noqa: E402
from gridnav.envs import GRID_ENV_ID  # noqa: E402
from gridnav.envs.grid_env import GridNavEnv  # noqa: E402
from gridnav.envs.grid_vector import GridNavVectorEnv  # noqa: E402
from gridnav._rng import entropy_words, fill_random, key_state, pcg64_keyed  # noqa: E402
from gridnav.envs.world_batch import WorldSlots  # noqa: E402
from gridnav.envs.worlds import (ENV_STREAM, FRESH_KEYS, WorldPool, draw_world_index, draw_world_indices,  # noqa: E402
                                 env_rng, env_world, world_tables)
from gridnav.errors import ConfigError, WorldGenerationError  # noqa: E402
from gridnav.evaluate import EVAL_STREAM, eval_worlds  # noqa: E402
from gridnav.expert import distance_field, optimal_moves  # noqa: E402
from gridnav.sensors import grid_sensors  # noqa: E402
from gridnav.world import GridWorld, WorldConfig  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

OBSERVATIONS = ["dist", "dist+dir", "dist+dir-sincos", "patch"]


@pytest.mark.parametrize("features", OBSERVATIONS)
def test_check_env_passes_with_render(features):
    env = gym.make(GRID_ENV_ID, features=features, render_mode="rgb_array", walls=2).unwrapped
    check_env(env)  # render check included
    obs, _ = env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (20 * 12, 20 * 12, 3)
    assert env.observation_space.contains(obs)


def test_make_and_attributes():
    env = gym.make(GRID_ENV_ID, size=12, min_distance=4.0, features="patch", patch_size=5)
    obs, info = env.reset(seed=3)
    u = env.unwrapped
    assert isinstance(u, GridNavEnv)
    assert obs.shape == (5 * 5 + 3,)
    assert u.cell == tuple(u.world.start)
    assert u.position == (u.cell[0] + 0.5, u.cell[1] + 0.5)
    assert set(info) == {"is_success", "collision", "optimal_actions"}
    masks = optimal_moves(u.world.occupancy, u.world.goal, "free")
    assert info["optimal_actions"] == int(masks[u.cell[1], u.cell[0]]) != 0
    # the patch is the occupancy around the agent, 1 outside the world, indexed [dy + h, dx + h]
    x, y = u.cell
    patch = obs[:25].reshape(5, 5)
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            cx, cy = x + dx, y + dy
            blocked = not (0 <= cx < 12 and 0 <= cy < 12) or u.world.occupancy[cy, cx]
            assert patch[dy + 2, dx + 2] == float(blocked)
    gx, gy = u.world.goal
    assert obs[25] == np.float32(math.hypot(gx - x, gy - y))


def test_bad_arguments_raise_config_error():
    with pytest.raises(ConfigError, match="features"):
        GridNavEnv(features="sonar")
    with pytest.raises(ConfigError, match="patch_size"):
        GridNavEnv(features="patch", patch_size=4)
    with pytest.raises(ConfigError, match="obstacle_prob"):
        GridNavEnv(obstacle_prob=1.5)
    env = GridNavEnv()
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="action"):
        env.step(8)


def _rollout(env, seed, steps, action_seed=0):
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info, env.unwrapped.world)]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(int(rng.integers(8)))
        out.append((obs, r, term, trunc, info, env.unwrapped.world))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info, env.unwrapped.world))
    return out


@pytest.mark.parametrize("kwargs", [dict(features="dist+dir"), dict(features="patch", end_on_collision=False,
                                                                     diagonal="no-corner-cut", walls=3,
                                                                     max_steps=30)])
def test_same_seed_same_actions_same_trajectory(kwargs):
    a = _rollout(gym.make(GRID_ENV_ID, **kwargs), seed=7, steps=150)
    b = _rollout(gym.make(GRID_ENV_ID, **kwargs), seed=7, steps=150)
    assert len(a) == len(b) > 150
    for (oa, ra, ta, ua, ia, wa), (ob, rb, tb, ub, ib, wb) in zip(a, b):
        assert np.array_equal(oa, ob) and ra == rb and ta == tb and ua == ub and ia == ib and wa == wb
    worlds = {id(w) for *_, w in a}
    assert len(worlds) > 3  # several episodes, each with its own world
    c = _rollout(gym.make(GRID_ENV_ID, **kwargs), seed=8, steps=5)
    assert c[0][5] != a[0][5]


def _compare_vector_to_scalar(kwargs, n, seed, steps):
    vec = gym.make_vec(GRID_ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    ref = gym.make_vec(GRID_ENV_ID, num_envs=n, vectorization_mode="sync", **kwargs)
    assert isinstance(vec.unwrapped, GridNavVectorEnv)
    assert vec.single_observation_space == ref.single_observation_space
    (ov, iv), (orf, irf) = vec.reset(seed=seed), ref.reset(seed=seed)
    assert np.array_equal(ov, orf) and ov.dtype == orf.dtype
    rng = np.random.default_rng(seed)
    ends = 0
    for _ in range(steps):
        acts = rng.integers(8, size=n)
        got, want = vec.step(acts), ref.step(acts)
        for g, w in zip(got[:4], want[:4]):
            assert g.dtype == w.dtype and np.array_equal(g, w)
        assert set(got[4]) == set(want[4])
        for key in want[4]:
            assert got[4][key].dtype == want[4][key].dtype and np.array_equal(got[4][key], want[4][key]), key
        assert [w for w in vec.unwrapped.worlds] == [e.unwrapped.world for e in ref.envs]
        assert np.array_equal(vec.unwrapped.cells, [e.unwrapped.cell for e in ref.envs])
        ends += int((got[2] | got[3]).sum())
    assert ends > n  # autoreset was exercised


@pytest.mark.parametrize("features", OBSERVATIONS)
def test_vector_env_equals_scalar_envs(features):
    _compare_vector_to_scalar(dict(features=features, shaping_gamma=0.95, num_worlds=40), n=6, seed=11, steps=120)


@pytest.mark.parametrize("kwargs", [
    dict(num_worlds=0, walls=3, diagonal="no-corner-cut"),
    dict(num_worlds=0, end_on_collision=False, max_steps=25, features="patch", patch_size=9),
])
def test_vector_env_equals_scalar_envs_fresh_worlds(kwargs):
    _compare_vector_to_scalar(kwargs, n=4, seed=5, steps=80)


def test_vector_env_equals_scalar_envs_fresh_worlds_rays_and_shaping():
    """Fresh worlds of another size, 16 rays and shaping (which reads the cost-to-go the batch
    computed): the same steps as the scalar env's Python worlds."""
    _compare_vector_to_scalar(dict(num_worlds=0, size=13, min_distance=5.0, obstacle_prob=0.2, rays=16,
                                   shaping_gamma=0.9, features="dist+dir-sincos"), n=5, seed=3, steps=80)


def test_vector_env_after_reset_seed_list_and_mask():
    vec = GridNavVectorEnv(num_envs=3, num_worlds=20)
    obs, _ = vec.reset(seed=[4, 9, 4])
    assert np.array_equal(obs[0], obs[2]) and vec.worlds[0] == vec.worlds[2] != vec.worlds[1]
    before = list(vec.worlds)
    vec.reset(seed=[1, 1, 1], options={"reset_mask": np.array([False, True, False])})
    assert vec.worlds[0] is before[0] and vec.worlds[2] is before[2]


HAND = """
....G
.....
.....
.....
S....
"""


def test_reward_and_shaping_on_a_hand_built_world():
    env = GridNavEnv(size=5, min_distance=2.0, step_cost=0.01, collision_penalty=1.0, arrival_reward=1.0,
                     shaping_gamma=0.9, shaping_scale=0.1)
    world = GridWorld.from_ascii(HAND)
    _, info = env.reset(seed=0, options={"world": world})
    assert env.cell == (0, 0) and info["optimal_actions"] == 0b10  # NE only
    r2 = math.sqrt(2.0)
    # NE: cost-to-go 4*sqrt2 -> 3*sqrt2; step length sqrt2
    _, r, term, _, info = env.step(1)
    assert r == pytest.approx(-0.01 * r2 + 0.9 * (-0.1 * 3 * r2) + 0.1 * 4 * r2, abs=1e-12)
    assert not term and not info["collision"] and env.cell == (1, 1)
    # W: to (0, 1), cost-to-go 1 + 3*sqrt2
    _, r, term, _, _ = env.step(6)
    assert r == pytest.approx(-0.01 + 0.9 * (-0.1 * (1 + 3 * r2)) + 0.1 * 3 * r2, abs=1e-12)
    # W again: off the map, a collision that ends the episode; phi(terminal) = 0
    _, r, term, trunc, info = env.step(6)
    assert term and not trunc and info["collision"] and not info["is_success"] and env.cell == (0, 1)
    assert r == pytest.approx(-0.01 - 1.0 + 0.1 * (1 + 3 * r2), abs=1e-12)


def test_optimal_actions_reach_the_goal_and_shaping_telescopes():
    """Following info['optimal_actions'] reaches the goal; with gamma = 1 the shaping terms sum
    to scale * d(start), so the return is arrival + (scale - step_cost) * d(start)."""
    env = GridNavEnv(walls=3, shaping_gamma=1.0, shaping_scale=0.1, step_cost=0.01)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        w = env.world
        d0 = distance_field(w.occupancy, w.goal)[w.start[1], w.start[0]]
        total, done = 0.0, False
        while not done:
            a = int(np.flatnonzero([(info["optimal_actions"] >> i) & 1 for i in range(8)])[0])
            x, y = env.cell
            _, r, term, trunc, info = env.step(a)
            assert env.cell == (x + DX[a], y + DY[a])
            total += r
            done = term or trunc
        assert term and info["is_success"] and info["optimal_actions"] == 0
        assert total == pytest.approx(1.0 + (0.1 - 0.01) * d0, abs=1e-9)


def test_truncation_at_max_steps():
    env = GridNavEnv(end_on_collision=False, max_steps=5)
    env.reset(seed=2)
    flags = []
    for _ in range(5):
        _, _, term, trunc, _ = env.step(0 if env.cell[1] == 0 else 4)  # shuttle N/S along the start column
        flags.append((term, trunc))
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def _steps_to_truncation(env, cap=1000):
    """Steps until the episode ends, shuttling east and west by the start of an open world
    whose goal is far away, and whether it was truncated."""
    world = GridWorld(np.zeros((20, 20), dtype=bool), (0, 0), (19, 19))
    env.reset(seed=0, options={"world": world})
    east = next(a for a in range(8) if (DX[a], DY[a]) == (1, 0))
    west = next(a for a in range(8) if (DX[a], DY[a]) == (-1, 0))
    for t in range(1, cap + 1):
        _, _, term, trunc, _ = env.step(east if t % 2 else west)
        if term or trunc:
            return t, bool(trunc)
    return cap, False


@pytest.mark.parametrize("kwargs, limit", [({}, 80), ({"max_episode_steps": 5}, 5), ({"max_steps": 150}, 150),
                                           ({"max_steps": 150, "max_episode_steps": 120}, 120),
                                           ({"max_steps": 30, "max_episode_steps": 120}, 30)])
def test_the_env_limit_and_gymnasiums_time_limit_do_not_collide(kwargs, limit):
    """``max_steps`` is the env's own limit (4 * size by default); ``gymnasium.make``'s
    ``max_episode_steps`` is Gymnasium's TimeLimit on top: the episode ends at the smaller."""
    assert _steps_to_truncation(gym.make(GRID_ENV_ID, **kwargs)) == (limit, True)


@pytest.mark.parametrize("num_envs", [1, 5])
def test_make_vec_time_limit_is_the_same_in_every_mode(num_envs):
    """``make_vec(..., max_episode_steps=n)`` hands n to the vector entry point, and to
    ``make`` (a TimeLimit) per env in sync mode: the same truncations either way."""
    kw = dict(end_on_collision=False, max_steps=40, max_episode_steps=7, walls=1)
    envs = [gym.make_vec(GRID_ENV_ID, num_envs, vectorization_mode=mode, **kw) for mode in ("vector_entry_point", "sync")]
    results = [e.reset(seed=11)[0] for e in envs]
    np.testing.assert_array_equal(*results)
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.integers(0, 8, num_envs)
        (o1, r1, t1, u1, _), (o2, r2, t2, u2, _) = (e.step(a) for e in envs)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_allclose(r1, r2, atol=1e-6)
        assert (t1 == t2).all() and (u1 == u2).all()
    assert envs[0].unwrapped.config.max_steps == 7


def test_env_worlds_are_disjoint_from_evaluation_worlds():
    assert ENV_STREAM != EVAL_STREAM
    env = GridNavEnv(num_worlds=0)
    for seed in (0, 1):
        evals = eval_worlds(env.config.world_config, 30, seed)
        env.reset(seed=seed)
        mine = [env.world]
        for _ in range(29):
            env.reset()
            mine.append(env.world)
        pooled = [GridNavEnv(num_worlds=30, world_seed=seed)._pool.get(k).world for k in range(30)]
        for w in mine + pooled:
            assert all(w != e for e in evals)
    # the streams themselves differ at the first draw
    assert env_rng(0, 0).random() != np.random.Generator(
        np.random.PCG64(np.random.SeedSequence(0, spawn_key=(EVAL_STREAM, 0)))).random()


def test_import_gridnav_registers_without_torch():
    code = ("import sys, gridnav, gymnasium; print('gridnav/GridNav-v0' in gymnasium.registry, "
            "[m for m in ('torch', 'xgboost', 'physics', 'viz', 'pymunk', 'rerun') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "True []"


# ----------------------------------------------------------------------------- batched worlds

@pytest.mark.parametrize("seed", [0, 1, 2**32 - 1, 2**32 + 7, 2**63 - 1, 2**64 + 3, 3**50])
def test_two_word_spawn_keys_match_numpy(seed):
    """The numba SeedSequence port with a key (ENV_STREAM, k), k across the 32-bit word
    boundaries, gives NumPy's state words and its first draws."""
    root = entropy_words(seed)
    for k in (0, 1, 2**31, 2**32 - 1, 2**32, 2**40 + 5, FRESH_KEYS - 1):
        want = np.random.SeedSequence(seed, spawn_key=(ENV_STREAM, k)).generate_state(4, np.uint64)
        assert np.array_equal(key_state(root, ENV_STREAM, k), want), k
        draws = np.empty(7)
        fill_random(pcg64_keyed(root, ENV_STREAM, k), draws)
        assert np.array_equal(draws, env_rng(seed, k).random(7)), k


def _keys(n, seed=0):
    """n world indices: small ones and uniform ones of [0, 2**62), as the envs draw them."""
    big = np.random.default_rng(seed).integers(FRESH_KEYS, size=n - n // 4)
    return np.concatenate([np.arange(n // 4), big]).astype(np.int64)


BATCH_CONFIGS = [
    (WorldConfig(), 8),
    (WorldConfig(size=13, obstacle_prob=0.3, wall_count=3, wall_max_len=6, min_start_goal_distance=5.0,
                 diagonal="no-corner-cut"), 16),
    (WorldConfig(size=27, obstacle_prob=0.05, wall_count=6, diagonal="no-corner-cut"), 8),
    (WorldConfig(size=9, obstacle_prob=0.35, min_start_goal_distance=4.0), 32),
    (WorldConfig(size=20, obstacle_prob=0.0, wall_count=4, wall_min_len=5, wall_max_len=20), 8),
]


@pytest.mark.parametrize("config, rays", BATCH_CONFIGS)
def test_batched_worlds_equal_the_python_reference(config, rays):
    """World k of the compiled batch is env_world(config, seed, k) bit for bit, and its tables
    (with and without the per-cell ones) are distance_field / optimal_moves / grid_sensors of
    that world, for 200 k per config (sizes, walls, obstacle densities, both diagonal rules)."""
    n, seed = 200, 5
    keys = _keys(n)
    full = WorldSlots(config, seed, n, rays, tables=True)
    full.build(keys, np.arange(n))
    reused = [WorldSlots(config, seed, 3, rays, tables=t) for t in (True, False)]  # 3 slots rewritten in turn
    unreachable = 0
    for j, k in enumerate(keys):
        w = env_world(config, seed, int(k))
        assert np.array_equal(full.occ[j], w.occupancy) and (tuple(full.start[j]), tuple(full.goal[j])) == (w.start, w.goal)
        dist = distance_field(w.occupancy, w.goal, config.diagonal)
        assert full.dist[j].tobytes() == dist.tobytes(), k  # the same float64 bits, inf included
        assert np.array_equal(full.reach[j], np.isfinite(dist).ravel())
        assert np.array_equal(full.moves[j], optimal_moves(w.occupancy, w.goal, config.diagonal, dist))
        ys, xs = np.nonzero(~w.occupancy)
        sens = np.zeros_like(full.sensors[j])
        sens[ys, xs] = grid_sensors(w.occupancy, np.stack([xs, ys], axis=1), rays)
        assert full.sensors[j].tobytes() == sens.tobytes(), k
        unreachable += int((np.isinf(dist) & ~w.occupancy).any())
        for again in reused:
            again.build(keys[j:j + 1], [j % 3])
            assert np.array_equal(again.occ[j % 3], w.occupancy) and again.dist[j % 3].tobytes() == dist.tobytes()
        assert reused[0].sensors[j % 3].tobytes() == sens.tobytes()
        assert np.array_equal(reused[0].moves[j % 3], full.moves[j])
    if config.obstacle_prob >= 0.3:
        assert unreachable > 0  # free cells cut off from the goal were among them


def test_batched_worlds_fail_as_generate_world_does():
    """Where generate_world gives up, the batch raises the same WorldGenerationError (either
    constraint), and the worlds before it in the batch are written."""
    config = WorldConfig(size=10, obstacle_prob=0.45, min_start_goal_distance=6.0, diagonal="no-corner-cut",
                         max_attempts=2)
    slots = WorldSlots(config, 3, 1, 8)
    outcomes = set()
    for k in range(60):
        try:
            want = env_world(config, 3, k)
        except WorldGenerationError as e:
            with pytest.raises(WorldGenerationError) as got:
                slots.build([k], [0])
            assert str(got.value) == str(e)
            outcomes.add(str(e).split()[1])
        else:
            slots.build([k], [0])
            assert np.array_equal(slots.occ[0], want.occupancy) and tuple(slots.goal[0]) == want.goal
            outcomes.add("ok")
    assert outcomes == {"ok", "free", "start"}  # successes and both failures were drawn
    ok = next(k for k in range(60) if _generates(config, k))
    bad = next(k for k in range(60) if not _generates(config, k))
    two = WorldSlots(config, 3, 2, 8)
    with pytest.raises(WorldGenerationError):
        two.build([ok, bad], [1, 0])
    assert np.array_equal(two.occ[1], env_world(config, 3, ok).occupancy)


def _generates(config, k):
    try:
        env_world(config, 3, k)
    except WorldGenerationError:
        return False
    return True


def test_pool_tables_equal_world_tables():
    """A pool (compiled batch) serves the tables world_tables computes in Python."""
    config = WorldConfig(size=11, obstacle_prob=0.2, wall_count=2, min_start_goal_distance=5.0)
    pool = WorldPool(config, 9, 30, rays=16)
    pool.fill([3, 7, 3, 29])
    assert pool.filled.sum() == 3
    for k in (3, 7, 29, 12):
        got, want = pool.get(k), world_tables(env_world(config, 9, k), config.diagonal, 16)
        assert got.world == want.world and got.sensors.dtype == want.sensors.dtype
        for a, b in ((got.dist, want.dist), (got.moves, want.moves), (got.sensors, want.sensors)):
            assert a.tobytes() == b.tobytes()
    assert pool.get(12) is pool.get(12)


def test_draw_world_indices_is_draw_world_index():
    """The vector env's batched draw gives each generator's draw_world_index and leaves it in
    the same state, for fresh worlds (PCG64's raw word, or another bit generator) and pools."""
    for make in (np.random.PCG64, np.random.Philox):
        for num_worlds in (0, 1000):
            a = [np.random.Generator(make(s)) for s in range(20)]
            b = [np.random.Generator(make(s)) for s in range(20)]
            for _ in range(50):
                got = draw_world_indices(a, num_worlds)
                assert got.dtype == np.int64 and got.tolist() == [draw_world_index(r, num_worlds) for r in b]
            assert [r.random() for r in a] == [r.random() for r in b]
