"""The physics Gymnasium environments (PhysicsNav-v0, PhysicsNavContinuous-v0): conformance,
determinism, vector == scalar, rewards on hand-built worlds, seeding, rendering, Rerun logging."""

import math
import subprocess
import sys

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("pymunk")

import gridnav  # noqa: E402,F401  (registers the environments)
from gridnav.envs import CONTINUOUS_ENV_ID, GRID_ENV_ID, PHYSICS_ENV_ID  # noqa: E402
from gridnav.errors import ConfigError  # noqa: E402
from gridnav.evaluate import eval_worlds  # noqa: E402
from gridnav.world import GridWorld  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from physics.envs import PhysicsNavVectorEnv, cost_to_go  # noqa: E402

IDS = [PHYSICS_ENV_ID, CONTINUOUS_ENV_ID]


def _actions(env_id, rng, n=None):
    if env_id == PHYSICS_ENV_ID:
        return rng.integers(8, size=n)
    return rng.uniform(-1, 1, size=(2,) if n is None else (n, 2)).astype(np.float32)


@pytest.mark.parametrize("env_id,features", [(PHYSICS_ENV_ID, "dist+dir"), (CONTINUOUS_ENV_ID, "dist+dir"),
                                             (CONTINUOUS_ENV_ID, "patch")])
def test_check_env_passes_with_render(env_id, features):
    env = gym.make(env_id, features=features, render_mode="rgb_array", walls=2, size=12, min_distance=4.0).unwrapped
    check_env(env)  # render check included
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (12 * 12, 12 * 12, 3)
    # the agent's disc is drawn at the continuous centre
    x, y = env.position
    row, col = int((12 - y) * 12), int(x * 12)
    assert tuple(frame[row, col]) == (220, 60, 40)


def _rollout(env, seed, steps, rng_seed=3):
    rng = np.random.default_rng(rng_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info, env.unwrapped.position)]
    for _ in range(steps):
        obs, r, te, tr, info = env.step(_actions(env.spec.id, rng))
        out.append((obs, r, te, tr, info, env.unwrapped.position))
        if te or tr:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info, env.unwrapped.position))
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_actions_same_trajectory(env_id):
    kw = dict(walls=2, physics={"sensor_noise_std": 0.05, "speed_noise_std": 0.1}, max_steps=20)
    a = _rollout(gym.make(env_id, **kw), seed=7, steps=60)
    b = _rollout(gym.make(env_id, **kw), seed=7, steps=60)
    assert len(a) == len(b) > 61  # episodes ended and reset
    for (oa, ra, ta, ua, ia, pa), (ob, rb, tb, ub, ib, pb) in zip(a, b):
        assert np.array_equal(oa, ob) and ra == rb and ta == tb and ua == ub and ia == ib and pa == pb
    c = _rollout(gym.make(env_id, **kw), seed=8, steps=3)
    assert not np.array_equal(c[0][0], a[0][0])


def test_worlds_are_the_grid_envs_and_sensors_read_like_the_grid():
    for seed in (0, 1, 2):
        grid = gym.make(GRID_ENV_ID, walls=3, diagonal="no-corner-cut")
        phys = gym.make(PHYSICS_ENV_ID, walls=3)
        og, _ = grid.reset(seed=seed)
        op, info = phys.reset(seed=seed)
        u = phys.unwrapped
        assert u.world == grid.unwrapped.world and u.cell == tuple(u.world.start)
        assert u.position == (u.world.start[0] + 0.5, u.world.start[1] + 0.5)
        assert set(info) == {"is_success", "collision", "optimal_actions", "sim_time"}
        assert np.array_equal(op[[0, 2, 4, 6, 8, 9]], og[[0, 2, 4, 6, 8, 9]])  # axis rays exact at a centre
        assert np.all(op[[1, 3, 5, 7]] <= og[[1, 3, 5, 7]])  # a diagonal may stop at a touched corner


HAND = """
.....
.....
.....
.....
S...G
"""


def test_continuous_reward_arrival_and_collision_on_a_hand_built_world():
    world = GridWorld.from_ascii(HAND)
    env = gym.make(CONTINUOUS_ENV_ID, size=5, min_distance=2.0, control_period=0.2, progress_scale=0.1,
                   step_cost=0.01, goal_radius=0.5).unwrapped
    env.reset(seed=0, options={"world": world})
    assert env.position == (0.5, 0.5) and cost_to_go(env._tables.dist, world.occupancy, env.position) == 4.0
    total, steps = 0.0, 0
    while True:
        d0 = cost_to_go(env._tables.dist, world.occupancy, env.position)
        _, r, te, tr, info = env.step(np.array([1.0, 0.0], np.float32))  # full speed east
        d1 = cost_to_go(env._tables.dist, world.occupancy, env.position)
        steps += 1
        expect = -0.01 * 3.0 * 0.2 + 0.1 * (d0 - d1) + (1.0 if info["is_success"] else 0.0)
        assert r == pytest.approx(expect, abs=1e-12) and not info["collision"]
        total += r
        if te:
            break
        assert steps < 20
    assert info["is_success"] and math.hypot(env.position[0] - 4.5, env.position[1] - 0.5) <= 0.5
    assert env.path_length == pytest.approx(env.position[0] - 0.5, abs=1e-6)  # a straight line east
    # south into the edge: a contact, the penalty, the end (end_on_collision)
    env.reset(seed=0, options={"world": world})
    for _ in range(10):
        _, r, te, _, info = env.step(np.array([0.0, -1.0], np.float32))
        if te:
            break
    assert te and info["collision"] and not info["is_success"] and r < -0.9


def test_discrete_move_and_collision_use_the_grid_reward():
    world = GridWorld.from_ascii(HAND)
    env = gym.make(PHYSICS_ENV_ID, size=5, min_distance=2.0).unwrapped
    _, info = env.reset(seed=0, options={"world": world})
    assert info["optimal_actions"] == 0b100  # E only
    _, r, te, _, info = env.step(2)
    assert env.cell == (1, 0) and not te and r == pytest.approx(-0.01) and info["sim_time"] > 0
    assert math.hypot(env.position[0] - 1.5, env.position[1] - 0.5) <= env.config.physics.settle_tolerance
    _, r, te, _, info = env.step(4)  # S: off the map
    assert te and info["collision"] and env.cell == (1, 0) and r == pytest.approx(-1.01)


def test_noise_streams_per_episode_and_from_options():
    kw = dict(physics={"sensor_noise_std": 0.2}, num_worlds=1)
    env = gym.make(PHYSICS_ENV_ID, **kw).unwrapped
    o1, _ = env.reset(seed=0)
    o2, _ = env.reset()
    assert env.world_index == 0 and not np.array_equal(o1[:8], o2[:8])  # same world, new noise
    w = eval_worlds(env.config.grid.world_config, 1, 5)[0]
    a, _ = env.reset(options={"world": w, "noise": (5, 0)})
    b, _ = gym.make(PHYSICS_ENV_ID, **kw).unwrapped.reset(seed=99, options={"world": w, "noise": (5, 0)})
    assert np.array_equal(a, b)
    from physics import PhysicsWorld, PhysicsConfig, noise_streams

    s, q = noise_streams(5, 0)
    ref = PhysicsWorld(w, PhysicsConfig(sensor_noise_std=0.2), rng=s, actuation_rng=q).read_sensors()[0]
    assert np.array_equal(a[:8], ref.astype(np.float32))


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_equals_scalar_envs(env_id):
    kw = dict(walls=1, max_steps=12, size=12, min_distance=4.0)
    n, seed = 3, 4
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    ref = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", **kw)
    assert isinstance(vec.unwrapped, PhysicsNavVectorEnv)
    assert vec.single_observation_space == ref.single_observation_space
    assert vec.single_action_space == ref.single_action_space
    (ov, _), (orf, _) = vec.reset(seed=seed), ref.reset(seed=seed)
    assert np.array_equal(ov, orf)
    rng = np.random.default_rng(seed)
    ends = 0
    for _ in range(30):
        acts = _actions(env_id, rng, n)
        got, want = vec.step(acts), ref.step(acts)
        for g, w in zip(got[:4], want[:4]):
            assert np.array_equal(g, w)
        for key in ("is_success", "collision", "optimal_actions", "sim_time"):
            assert np.array_equal(got[4][key], want[4][key]), key
        assert np.array_equal(vec.unwrapped.positions, [e.unwrapped.position for e in ref.envs])
        ends += int((got[2] | got[3]).sum())
    assert ends > n  # autoreset was exercised
    assert len(vec.render()) == n if vec.render_mode else vec.render() is None


def test_bad_keyword_arguments_raise_config_error():
    with pytest.raises(ConfigError, match="control_period"):
        gym.make(PHYSICS_ENV_ID, control_period=0.1)
    with pytest.raises(ConfigError, match="physics"):
        gym.make(CONTINUOUS_ENV_ID, physics={"radius": 0.2})
    with pytest.raises(ConfigError, match="goal_radius"):
        gym.make(CONTINUOUS_ENV_ID, goal_radius=0.0)
    with pytest.raises(ConfigError, match="agent_radius"):
        gym.make(CONTINUOUS_ENV_ID, physics={"agent_radius": 0.7})
    env = gym.make(CONTINUOUS_ENV_ID).unwrapped
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="action"):
        env.step(np.array([np.nan, 0.0]))


def test_registration_imports_nothing_of_physics():
    code = ("import sys, gridnav, gymnasium; print(all(i in gymnasium.registry for i in "
            f"{IDS!r}), [m for m in ('physics', 'pymunk', 'viz') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "True []"


# ----------------------------------------------------------------------------- Rerun recorder

def test_rerun_recorder_logs_each_episode(tmp_path):
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    from viz.env_recorder import RerunRecorder

    path = tmp_path / "env.rrd"
    env = RerunRecorder(gym.make(CONTINUOUS_ENV_ID, walls=1, max_steps=6), path)
    rng = np.random.default_rng(0)
    env.reset(seed=2)
    lengths, positions = [], [[env.unwrapped.position]]
    for _ in range(2):
        n = 0
        while True:
            _, _, te, tr, _ = env.step(_actions(CONTINUOUS_ENV_ID, rng))
            n += 1
            positions[-1].append(env.unwrapped.position)
            if te or tr:
                break
        lengths.append(n)
        env.reset()
        positions.append([env.unwrapped.position])
    env.close()  # writes the file; the third episode has no step yet
    from pathlib import Path

    rerun_cli = Path(sys.executable).with_name("rerun")
    if rerun_cli.exists():
        res = subprocess.run([str(rerun_cli), "rrd", "verify", str(path)], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
    assert not list(tmp_path.glob(".*part*"))
    chunks = {}
    for c in RrdReader(path).stream():
        chunks.setdefault(c.entity_path, []).append(c.to_record_batch())
    for k, n in enumerate(lengths):
        p = f"/episodes/{k}"
        for e in ("world/obstacles", "world/goal", "agent/trail", "agent/rays/physics", "log"):
            assert p + "/" + e in chunks, e
        centres = [v for b in chunks[p + "/agent/body"] if "Ellipsoids3D:centers" in b.schema.names
                   and "step" in b.schema.names for v in b.column("Ellipsoids3D:centers").to_pylist()]
        np.testing.assert_allclose(np.array([c[0] for c in centres])[:, :2], positions[k], atol=1e-5)
        rewards = [v for b in chunks[p + "/reward"] if "Scalars:scalars" in b.schema.names
                   for v in b.column("Scalars:scalars").to_pylist()]
        assert len(rewards) == n
        actions = [v for b in chunks[p + "/action"] if "Scalars:scalars" in b.schema.names
                   for v in b.column("Scalars:scalars").to_pylist()]
        assert len(actions) == n and all(len(a) == 2 for a in actions)
        rays = [v for b in chunks[p + "/agent/rays/physics"] if "LineStrips3D:strips" in b.schema.names
                for v in b.column("LineStrips3D:strips").to_pylist()]
        assert len(rays) == n + 1 and all(len(r) == 8 for r in rays)
