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


def _parity(env_id, kw, n, steps, seed=4, max_episode_steps=None):
    """Step the native vector env and SyncVectorEnv over the scalar env with the same seeds and
    actions; assert the contract at every step (observations and rewards within 1e-6, the ends
    and infos identical) and that the agents' positions are the same floats. Returns (ends,
    collisions, the vector env)."""
    extra = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw, **extra)
    ref = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", **kw, **extra)
    assert isinstance(vec.unwrapped, PhysicsNavVectorEnv)
    assert vec.single_observation_space == ref.single_observation_space
    assert vec.single_action_space == ref.single_action_space
    (ov, iv), (orf, irf) = vec.reset(seed=seed), ref.reset(seed=seed)
    np.testing.assert_allclose(ov, orf, rtol=0, atol=1e-6)
    assert all(np.array_equal(iv[k], irf[k]) for k in ("is_success", "collision", "optimal_actions", "sim_time"))
    rng = np.random.default_rng(seed)
    ends = collisions = 0
    for _ in range(steps):
        acts = _actions(env_id, rng, n)
        (og, rg, tg, ug, ig), (ow, rw, tw, uw, iw) = vec.step(acts), ref.step(acts)
        np.testing.assert_allclose(og, ow, rtol=0, atol=1e-6)
        np.testing.assert_allclose(rg, rw, rtol=0, atol=1e-6)
        assert np.array_equal(tg, tw) and np.array_equal(ug, uw)
        for key in ("is_success", "collision", "optimal_actions"):
            assert np.array_equal(ig[key], iw[key]), key
        np.testing.assert_allclose(ig["sim_time"], iw["sim_time"], rtol=0, atol=1e-9)
        assert np.array_equal(vec.unwrapped.positions, [e.unwrapped.position for e in ref.envs])
        ends += int((tg | ug).sum())
        collisions += int(ig["collision"].sum())
    assert vec.unwrapped.worlds == [e.unwrapped.world for e in ref.envs]
    return ends, collisions, vec


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("num_worlds", [0, 5])
def test_vector_env_equals_sync_env(env_id, num_worlds):
    """The contract, over a few hundred steps with collisions and autoresets, fresh and pool
    worlds (5 pool worlds for 6 envs: agents share a world's Space)."""
    kw = dict(walls=2, size=12, min_distance=4.0, num_worlds=num_worlds)
    steps = 150 if env_id == PHYSICS_ENV_ID else 300
    ends, collisions, vec = _parity(env_id, kw, n=6, steps=steps)
    assert ends > 40 and collisions > 30  # autoreset and the contacts were exercised
    frames = vec.render() if vec.render_mode else None
    assert frames is None


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_equals_sync_env_with_noise_and_other_sensors(env_id):
    """Sensor and actuation noise (the episode streams, drawn ahead in blocks), 16 thick rays
    with a range (the scalar env's segment-query sensors), no end on a collision, shaping, a
    time limit from make_vec."""
    kw = dict(walls=2, size=10, min_distance=3.0, num_worlds=3, rays=16, end_on_collision=False,
              shaping_gamma=0.99, physics={"sensor_noise_std": 0.05, "speed_noise_std": 0.1,
                                           "heading_noise_std": 0.1, "ray_radius": 0.05, "sensor_range": 4.0})
    ends, collisions, _ = _parity(env_id, kw, n=4, steps=60, max_episode_steps=9)
    assert ends >= 4 * 6 and collisions > 5


def test_observed_velocity_is_the_agents_and_the_vector_env_agrees():
    """``observe_velocity``: two trailing columns, the body's velocity / max_speed clipped to
    [-1, 1] (zero at a reset), the same in the vector env; the 8-move env and the patch
    observation refuse it."""
    env = gym.make(CONTINUOUS_ENV_ID, walls=0, size=12, min_distance=6.0, observe_velocity=True)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (12,) and env.observation_space.contains(obs) and np.array_equal(obs[-2:], [0.0, 0.0])
    body = env.unwrapped.physics_world.agent_body
    for v, seen in (((1.5, -0.75), [0.5, -0.25]), ((4.5, -9.0), [1.0, -1.0])):  # max_speed 3
        body.velocity = v
        np.testing.assert_allclose(env.unwrapped._observe()[-2:], seen, rtol=0, atol=1e-7)
    kw = dict(walls=2, size=12, min_distance=4.0, num_worlds=0, observe_velocity=True)
    ends, collisions, vec = _parity(CONTINUOUS_ENV_ID, kw, n=4, steps=120)
    assert ends > 10 and collisions > 5
    with pytest.raises(ConfigError, match="observe_velocity"):
        gym.make(PHYSICS_ENV_ID, observe_velocity=True)
    with pytest.raises(ConfigError, match="observe_velocity"):
        gym.make(CONTINUOUS_ENV_ID, features="patch", observe_velocity=True)


def test_vector_env_patch_observation_and_eviction(monkeypatch):
    """More pool worlds than kept Spaces: the least recently used free one is rebuilt for the
    next world, results unchanged; the patch observation."""
    import physics.batched

    monkeypatch.setattr(physics.batched, "MIN_CACHED", 4)
    kw = dict(walls=1, size=8, min_distance=3.0, num_worlds=40, features="patch")
    _, _, vec = _parity(PHYSICS_ENV_ID, kw, n=1, steps=60)
    sim = vec.unwrapped._sim
    assert sim.cached == 4 and len(sim._spaces) == 4  # the four Spaces served every world


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_keeps_its_spaces_and_honours_reset_mask(env_id):
    kw = dict(walls=1, size=10, min_distance=3.0)
    vec = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", render_mode="rgb_array", **kw)
    obs, _ = vec.reset(seed=1)
    sim = vec.unwrapped._sim
    spaces = [ws.space for ws in sim._spaces]
    worlds = vec.unwrapped.worlds
    rng = np.random.default_rng(0)
    for _ in range(40):
        vec.step(_actions(env_id, rng, 3))
    assert [ws.space for ws in sim._spaces] == spaces  # a reset swaps the shapes, never the Space
    before = vec.unwrapped.worlds
    obs2, _ = vec.reset(options={"reset_mask": np.array([False, True, False])})
    after = vec.unwrapped.worlds
    assert after[0] is before[0] and after[2] is before[2] and after[1] != before[1]
    assert worlds[0] != before[0] or worlds[1] != before[1]  # 40 steps ended some episodes
    frames = vec.render()
    assert len(frames) == 3 and all(f.shape == (120, 120, 3) for f in frames)
    bad = np.full((3, 2), np.nan, dtype=np.float32) if env_id == CONTINUOUS_ENV_ID else np.array([0, 9, 1])
    with pytest.raises(ConfigError, match="actions"):
        vec.step(bad)


def test_compiled_ports_equal_the_python_they_port():
    """CPython's math.hypot, pymunk's Vec2d.length, PhysicsWorld._command, the env's cost-to-go,
    geometry's boxes: the compiled versions give the same floats."""
    import pymunk

    from physics import PhysicsConfig, PhysicsWorld, noise_streams
    from physics.geometry import box_shapes, merged_boxes, merged_rectangles, reshape_box
    from physics.lockstep import command, cost_to_go as compiled_cost, py_hypot, py_hypots, speed

    rng = np.random.default_rng(0)
    xs = np.concatenate([rng.normal(0, s, 20000) for s in (1e-3, 0.3, 3.0, 20.0)] + [[0.0, -0.0, 5e-324, 1e300]])
    ys = rng.permutation(xs)
    got = py_hypots(xs, ys)
    assert [float(g) for g in got] == [math.hypot(x, y) for x, y in zip(xs.tolist(), ys.tolist())]
    assert py_hypot(math.inf, math.nan) == math.inf and math.isnan(py_hypot(1.0, math.nan))
    assert all(speed(x, y, 2.0) == pymunk.Vec2d(x, y).length for x, y in zip(xs[:3000].tolist(), ys[:3000].tolist()))
    world = eval_worlds(GridNavConfigForTests.world_config, 1, 3)[0]
    cfg = PhysicsConfig(speed_noise_std=0.2, heading_noise_std=0.3)
    pw = PhysicsWorld(world, cfg, actuation_rng=noise_streams(1, 2)[1])
    normals = noise_streams(1, 2)[1].normal(0.0, 1.0, 400)
    for k, (vx, vy) in enumerate(rng.uniform(-5, 5, (200, 2)).tolist()):
        want = pw._command(vx, vy)
        assert command(vx, vy, True, normals[2 * k], normals[2 * k + 1], 0.2, 0.3, cfg.max_speed) == want
    from gridnav.envs.worlds import world_tables

    t = world_tables(world, "no-corner-cut")
    for px, py in rng.uniform(0.3, world.size - 0.3, (2000, 2)).tolist():
        assert compiled_cost(t.dist, world.occupancy, px, py) == cost_to_go(t.dist, world.occupancy, (px, py))
    for occ in (rng.random((n, n)) < p for n, p in ((1, 0.5), (7, 0.3), (20, 0.5), (20, 0.9))):
        assert merged_boxes(occ).tolist() == [list(r) for r in merged_rectangles(occ)]
    space = pymunk.Space()
    new, old = box_shapes(space.static_body, [(2, 3, 5, 4)])[0], box_shapes(space.static_body, [(0, 0, 1, 1)])[0]
    reshape_box(old, (2, 3, 5, 4))
    assert old.get_vertices() == new.get_vertices() and old.filter == new.filter and old.friction == new.friction


class GridNavConfigForTests:
    from gridnav.envs.config import GridNavConfig

    world_config = GridNavConfig(size=12, walls=2, min_distance=4.0, diagonal="no-corner-cut").world_config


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


def test_vector_envs_example_runs_headless_and_agrees_with_sync():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "examples/vector_envs.py", "--envs", "4", "--steps", "12"], cwd=root,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 3 and all(line.endswith("same results: True") for line in lines), r.stdout
