"""RL wiring: a few thousand steps of PPO and DQN, saved as safetensors + JSON, reloaded into a
PolicyNet that acts exactly as the SB3 model, and run by gridnav.evaluate's closed loop."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gridnav.envs.grid_env import GridNavEnv  # noqa: E402
from gridnav.errors import ConfigError, ModelFileError  # noqa: E402
from gridnav.evaluate import EvalConfig, evaluate  # noqa: E402
from gridnav.rl import RLConfig, RLPolicy, check_algo_env, default_config, load_policy, train  # noqa: E402
from gridnav.rl.preprocess import ObsTransform, column_kinds, transform_spec  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _observations(env_kwargs, n=400, seed=123):
    env = GridNavEnv(**env_kwargs)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(n):
        out.append(obs)
        obs, _, term, trunc, _ = env.step(int(rng.integers(8)))
        if term or trunc:
            obs, _ = env.reset()
    return np.array(out)


@pytest.mark.parametrize("algo,env", [("ppo", {"features": "dist+dir", "shaping_gamma": 0.99}),
                                      ("dqn", {"features": "patch", "patch_size": 5})])
def test_train_save_reload_acts_identically(tmp_path, algo, env):
    cfg = RLConfig(algo=algo, env=env, steps=2048, n_envs=4, n_steps=128, batch_size=64, n_epochs=2)
    calls = []
    res = train(cfg, progress=lambda done, total, stats: calls.append((done, total, stats)))
    assert calls and calls[-1][0] == cfg.steps and calls[-1][1] == cfg.steps
    assert len(res.curve.returns) == len(res.curve.timesteps) > 10
    assert np.all(np.diff(res.curve.timesteps) >= 0) and res.curve.timesteps[-1] <= cfg.steps
    out = res.save(tmp_path / "pol")
    assert sorted(p.name for p in out.iterdir()) == ["policy.json", "policy.safetensors"]
    meta = json.loads((out / "policy.json").read_text())
    assert meta["env_kwargs"] == env and meta["info"]["algo"] == algo
    spec = meta["obs_transform"]
    assert len(spec["kinds"]) == meta["obs_dim"] and (("angle" in spec["kinds"]) == (algo == "ppo"))
    net, _ = load_policy(out)
    obs = _observations(env)
    want, _ = res.model.predict(obs, deterministic=True)
    got = net.act(obs)
    assert np.array_equal(got, want)
    assert len(np.unique(want)) > 1 or algo == "ppo"  # DQN after 2k steps is far from constant
    # the same policy in gridnav.evaluate's closed loop, deterministic across runs
    pol = RLPolicy.load(out)
    s1, eps1 = evaluate(pol, GridNavEnv(**env).config.world_config, worlds=20, seed=3, config=EvalConfig())
    s2, eps2 = evaluate(RLPolicy.load(out), GridNavEnv(**env).config.world_config, worlds=20, seed=3)
    assert [e.actions for e in eps1] == [e.actions for e in eps2]
    # the policy's first move in each world is what the net says for the env's observation there
    for e in eps1[:5]:
        ge = GridNavEnv(**env)
        o, _ = ge.reset(options={"world": e.world})
        assert e.actions[0] == int(net.act(o[None])[0])


def test_same_seed_same_policy(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where SB3's default logger would write
    cfg = RLConfig(algo="ppo", steps=512, n_envs=2, n_steps=128, batch_size=64, n_epochs=1)
    a, b = train(cfg), train(cfg)
    assert not list(tmp_path.glob("SB3-*"))  # training leaves no SB3-<time> log folder behind
    obs = _observations(cfg.env, n=200)
    assert np.array_equal(a.net.act(obs), b.net.act(obs))
    assert np.array_equal(a.curve.returns, b.curve.returns)


def test_bad_config_and_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="algo"):
        RLConfig(algo="sac")  # on the grid env
    with pytest.raises(ConfigError, match="control_period"):
        RLConfig(env_id="gridnav/PhysicsNav-v0", env={"control_period": 0.1})
    with pytest.raises(ConfigError, match="agent_radius"):
        RLConfig(algo="sac", env_id="gridnav/PhysicsNavContinuous-v0", env={"physics": {"agent_radius": 2.0}})
    with pytest.raises(ConfigError, match="Box"):
        check_algo_env("dqn", "gridnav/PhysicsNavContinuous-v0")
    with pytest.raises(ConfigError, match="env"):
        check_algo_env("ppo", "CartPole-v1")
    with pytest.raises(ConfigError, match="vec_env"):
        RLConfig(vec_env="subproc")
    assert check_algo_env("ppo", "gridnav/GridNav-v0") == "discrete"
    with pytest.raises(ConfigError, match="features"):
        RLConfig(env={"features": "sonar"})
    (tmp_path / "policy.json").write_text('{"format": "something-else"}')
    with pytest.raises(ModelFileError):
        load_policy(tmp_path)
    with pytest.raises(ModelFileError):
        load_policy(tmp_path / "missing")


def test_observation_transform_values_and_json_round_trip():
    env = GridNavEnv(features="dist+dir")
    spec = transform_spec(env.observation_space, "dist+dir")
    assert spec["kinds"] == ["nearness"] * 8 + ["linear", "angle"]
    spec = json.loads(json.dumps(spec))  # what the policy's JSON holds
    t = ObsTransform(spec)
    far = 19 * math.sqrt(2.0)
    obs = np.array([[0, 1, 3, 19, 0, 0, 0, 0, far, 0.0], [0] * 8 + [0.0, math.pi / 2]], dtype=np.float32)
    import torch

    y = t(torch.as_tensor(obs)).numpy()
    assert t.out_dim == 11 and y.shape == (2, 11)
    # order: linear columns, nearness columns, sin, cos of the angle columns
    np.testing.assert_allclose(y[0, 0], 1.0, atol=1e-6)
    np.testing.assert_allclose(y[1, 0], -1.0, atol=1e-6)
    np.testing.assert_allclose(y[0, 1:5], [1.0, 0.0, -0.5, -0.9], atol=1e-6)
    np.testing.assert_allclose(y[:, 9:], [[0.0, 1.0], [1.0, 0.0]], atol=1e-6)
    with pytest.raises(ConfigError):
        ObsTransform({**spec, "kinds": spec["kinds"][:-1]})
    # an env's columns past the feature set's (the continuous env's velocity) are linear;
    # the ray count comes from the env, not from the width
    assert column_kinds("dist+dir", 12) == ["nearness"] * 8 + ["linear", "angle", "linear", "linear"]
    assert column_kinds("dist+dir", 18, rays=16) == ["nearness"] * 16 + ["linear", "angle"]
    with pytest.raises(ConfigError, match="obs_dim"):
        column_kinds("dist+dir", 12, rays=16)


def test_native_adapter_steps_the_same_episodes_as_scalar_envs():
    from stable_baselines3.common.env_util import make_vec_env

    from gridnav.rl.vec import NativeVecEnv

    kw = {"features": "dist+dir"}
    a = NativeVecEnv(4, kw, seed=5)
    b = make_vec_env(GridNavEnv, n_envs=4, seed=5, env_kwargs=kw)
    oa, ob = a.reset(), b.reset()
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(300):
        assert np.array_equal(oa, ob)
        act = rng.integers(8, size=4)
        a.step_async(act)
        b.step_async(act)
        oa, ra, da, ia = a.step_wait()
        ob, rb, db, ib = b.step_wait()
        assert np.array_equal(ra, rb) and np.array_equal(da, db)
        for x, y in zip(ia, ib):
            assert x["is_success"] == y["is_success"]
            assert x["TimeLimit.truncated"] == y.get("TimeLimit.truncated", False)
            if "terminal_observation" in y:
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
        dones += int(da.sum())
    assert dones > 20


def test_default_configs():
    ppo, dqn = default_config("ppo"), default_config("dqn", steps=10)
    sac = default_config("sac")
    assert sac.env_id == "gridnav/PhysicsNavContinuous-v0" and check_algo_env("ppo", sac.env_id) == "box"
    assert sac.env["observe_velocity"] and default_config("ppo", env_id=sac.env_id).env["observe_velocity"]
    assert ppo.algo == "ppo" and ppo.steps == 200_000 and "shaping_gamma" not in ppo.env
    assert dqn.algo == "dqn" and dqn.steps == 10 and dqn.learning_rate == 5e-4 and dqn.n_envs == 4
    phys = default_config("ppo", env_id="gridnav/PhysicsNav-v0")  # the env's own budget
    assert phys.steps == 1_000_000 and default_config("ppo", env_id="gridnav/PhysicsNav-v0", steps=7).steps == 7
    rec = default_config("recurrent-ppo")
    assert (rec.n_envs, rec.n_steps, rec.n_epochs, rec.batch_size) == (32, 64, 4, 1024) and rec.steps == 3_000_000
    assert rec.env["shaping_gamma"] == rec.gamma and rec.env["end_on_collision"] is False
    assert default_config("recurrent-ppo", env_id="gridnav/PhysicsNav-v0").steps == 1_200_000


def test_rl_baseline_example_runs():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "examples/rl_baseline.py", "--steps", "1024", "--worlds", "10"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    assert "ppo: 1,024 steps" in r.stdout and "on 10 fresh worlds of seed 0: success" in r.stdout
    kw = '{"features": "dist+dir", "walls": 0, "rays": 8}'  # an observation variant, on validation worlds
    r = subprocess.run([sys.executable, "examples/rl_baseline.py", "--algo", "sac", "--steps", "300", "--worlds", "3",
                        "--eval-seed", "7", "--env-kwargs", kw], capture_output=True, text=True, cwd=ROOT, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    assert "(physics, {'features': 'dist+dir', 'walls': 0, 'rays': 8}) on 3 fresh worlds of seed 7" in r.stdout


# ----------------------------------------------------------------------------- physics envs

PHYS = "gridnav/PhysicsNav-v0"
CONT = "gridnav/PhysicsNavContinuous-v0"


def _env_observations(env_id, env_kwargs, n=150, seed=9):
    import gymnasium as gym

    env = gym.make(env_id, **env_kwargs)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(n):
        out.append(obs)
        obs, _, term, trunc, _ = env.step(env.action_space.sample() if env_id == CONT else int(rng.integers(8)))
        if term or trunc:
            obs, _ = env.reset()
    return np.array(out)


@pytest.mark.parametrize("algo,env_id", [("sac", CONT), ("ppo", CONT), ("ppo", PHYS)])
def test_physics_train_save_reload_acts_identically(tmp_path, algo, env_id):
    env = {"features": "dist+dir", "max_steps": 25, **({"observe_velocity": True} if algo == "sac" else {})}
    cfg = RLConfig(algo=algo, env_id=env_id, env=env, steps=1200, n_envs=2, n_steps=128, batch_size=64,
                   n_epochs=1, learning_starts=200)
    res = train(cfg)
    assert len(res.curve.returns) > 5
    out = res.save(tmp_path / "pol")
    meta = json.loads((out / "policy.json").read_text())
    assert meta["env"] == env_id and meta["env_kwargs"] == env
    assert meta["kind"] == ("discrete" if env_id == PHYS else "box")
    net, _ = load_policy(out)
    obs = _env_observations(env_id, env)
    want, _ = res.model.predict(obs, deterministic=True)
    got = net.act(obs)
    if env_id == PHYS:
        assert np.array_equal(got, want)
        pol = RLPolicy.load(out)  # in gridnav.evaluate's closed loop on the physics backend
        cfg_e = EvalConfig(backend="physics")
        import gymnasium as gym
        import physics  # noqa: F401  (registers the backend)

        pe = gym.make(PHYS, **env).unwrapped
        s, eps = evaluate(pol, pe.config.grid.world_config, worlds=4, seed=2, config=cfg_e)
        for i, e in enumerate(eps):  # the evaluation's observation columns are the env's observation
            o, _ = pe.reset(options={"world": e.world, "noise": (2, i)})
            assert e.actions[0] == int(net.act(o[None])[0])
    else:
        assert got.dtype == np.float32 and got.shape == (len(obs), 2)
        np.testing.assert_allclose(got, want, atol=1e-6)  # SB3's own squash / clip
        assert np.abs(got).max() <= 1.0 and np.unique(got[:, 0]).size > 10
        pol = RLPolicy.load(out)  # a ContinuousRLPolicy, driven by the physics backend's own loop
        assert pol.continuous and pol.env_kwargs == meta["env_kwargs"]
        import physics  # noqa: F401  (registers the backend)
        from gridnav.world import WorldConfig

        cfg_e = EvalConfig(backend="physics")
        wc = WorldConfig(size=env.get("size", 20), diagonal="no-corner-cut")
        s1, e1 = evaluate(pol, wc, worlds=4, seed=3, config=cfg_e)
        s2, e2 = evaluate(RLPolicy.load(out), wc, worlds=4, seed=3, config=cfg_e)
        assert [e.actions for e in e1] == [e.actions for e in e2] and s1["episodes"] == 4
        assert all(e.steps >= 1 for e in e1) and s1["spl"] <= s1["success_rate"]
        with pytest.raises(ConfigError, match="velocity commands"):
            evaluate(pol, wc, worlds=2, seed=3, config=EvalConfig())


def test_physics_evaluation_drives_the_body_the_policy_was_trained_with(tmp_path, capsys):
    """`gridnav evaluate --backend physics` of a policy trained with non-default physics uses
    that physics (it used the defaults)."""
    import physics
    from gridnav.app.cli import main
    from gridnav.world import WorldConfig

    phys = {"agent_radius": 0.45, "sensor_noise_std": 0.5}
    env = {"features": "dist+dir", "max_steps": 25, "physics": phys}
    res = train(RLConfig(algo="ppo", env_id=PHYS, env=env, steps=256, n_envs=2, n_steps=128, batch_size=64, n_epochs=1))
    out = res.save(tmp_path / "pol")
    assert RLPolicy.load(out).env_extras["physics"] == phys
    assert main(["evaluate", "--policy", str(out), "--backend", "physics", "--worlds", "8", "--seed", "1",
                 "--json", str(tmp_path / "m.json")]) == 0
    got = json.loads((tmp_path / "m.json").read_text())
    keys = ("success_rate", "spl", "collision_rate", "mean_steps")
    world = WorldConfig(diagonal="no-corner-cut")

    def summary(**physics_kw):
        cfg = EvalConfig(backend="physics", options=physics.PhysicsConfig(**physics_kw))
        return evaluate(RLPolicy.load(out), world, worlds=8, seed=1, config=cfg)[0]

    trained, default = summary(**phys), summary()
    assert [got[k] for k in keys] == [trained[k] for k in keys]
    assert [default[k] for k in keys] != [trained[k] for k in keys]


def test_native_adapter_on_a_physics_env_steps_the_same_episodes_as_scalar_envs():
    from stable_baselines3.common.env_util import make_vec_env

    from gridnav.rl.vec import NativeVecEnv

    kw = {"features": "dist+dir", "max_steps": 8}
    a = NativeVecEnv(3, kw, seed=5, env_id=CONT)
    b = make_vec_env(CONT, n_envs=3, seed=5, env_kwargs=kw)
    oa, ob = a.reset(), b.reset()
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(30):
        assert np.array_equal(oa, ob)
        act = rng.uniform(-1, 1, size=(3, 2)).astype(np.float32)
        a.step_async(act)
        b.step_async(act)
        oa, ra, da, ia = a.step_wait()
        ob, rb, db, ib = b.step_wait()
        assert np.array_equal(ra, rb) and np.array_equal(da, db)
        for x, y in zip(ia, ib):
            assert x["is_success"] == y["is_success"] and x["collision"] == y["collision"]
            if "terminal_observation" in y:
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
        dones += int(da.sum())
    assert dones > 3
