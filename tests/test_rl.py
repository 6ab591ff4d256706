"""RL wiring: a few thousand steps of PPO and DQN, saved as safetensors + JSON, reloaded into a
PolicyNet that acts exactly as the SB3 model, and run by gridnav.evaluate's closed loop."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gridnav.envs.grid_env import GridNavEnv  # noqa: E402
from gridnav.errors import ConfigError, ModelFileError  # noqa: E402
from gridnav.evaluate import EvalConfig, evaluate  # noqa: E402
from gridnav.rl import RLConfig, RLPolicy, load_policy, train  # noqa: E402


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


def test_same_seed_same_policy(tmp_path):
    cfg = RLConfig(algo="ppo", steps=512, n_envs=2, n_steps=128, batch_size=64, n_epochs=1)
    a, b = train(cfg), train(cfg)
    obs = _observations(cfg.env, n=200)
    assert np.array_equal(a.net.act(obs), b.net.act(obs))
    assert np.array_equal(a.curve.returns, b.curve.returns)


def test_bad_config_and_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="algo"):
        RLConfig(algo="sac")
    with pytest.raises(ConfigError, match="features"):
        RLConfig(env={"features": "sonar"})
    (tmp_path / "policy.json").write_text('{"format": "something-else"}')
    with pytest.raises(ModelFileError):
        load_policy(tmp_path)
    with pytest.raises(ModelFileError):
        load_policy(tmp_path / "missing")
