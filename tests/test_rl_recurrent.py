"""Recurrent PPO (sb3-contrib's RecurrentPPO) and invalid-action masking (MaskablePPO, and masks
applied when a saved policy acts): trained at tiny budgets, saved as safetensors + JSON,
reloaded, driven by gridnav evaluate's lockstep loop; tampered recurrent folders refused."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

import torch  # noqa: E402

from gridnav.backend import GridBackend  # noqa: E402
from gridnav.envs import PHYSICS_ENV_ID  # noqa: E402
from gridnav.envs.grid_env import GridNavEnv  # noqa: E402
from gridnav.errors import ConfigError  # noqa: E402
from gridnav.evaluate import EvalConfig, evaluate, run_episodes  # noqa: E402
from gridnav.rl import RLConfig, RLPolicy, default_config, load_policy, save_policy, train  # noqa: E402
from gridnav.rl.policy import META, WEIGHTS, RecurrentRLPolicy  # noqa: E402
from gridnav.rl.recurrent import RecurrentPolicyNet  # noqa: E402
from gridnav.rl.vec import NativeVecEnv  # noqa: E402
from gridnav.world import WorldConfig  # noqa: E402
from test_bad_folders import _meta, _weights, refused_tampered  # noqa: E402
from test_bad_folders import _state as _state_at  # noqa: E402
from test_bad_input import refused  # noqa: E402

ENV3 = {"features": "dist+dir", "walls": 3, "end_on_collision": False}
"""3-wall worlds where a collision does not end the episode: long episodes, many blocked moves."""
TINY = dict(n_envs=2, n_steps=64, batch_size=64, n_epochs=2, hidden=(16,))


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Tiny LSTMs run ~10x faster on one torch thread than on a shared machine's two."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def recurrent(tmp_path_factory):
    """A recurrent-ppo policy trained for 256 steps on 3-wall worlds, and its saved folder."""
    res = train(RLConfig(algo="recurrent-ppo", env=ENV3, steps=256, lstm_hidden=16, **TINY))
    return res, res.save(tmp_path_factory.mktemp("rec") / "rec")


@pytest.fixture(scope="module")
def masked(tmp_path_factory):
    """A MaskablePPO policy (ppo --mask) trained for 256 steps on 3-wall worlds, saved."""
    res = train(RLConfig(algo="ppo", mask=True, env=ENV3, steps=256, **TINY))
    return res, res.save(tmp_path_factory.mktemp("mask") / "mask")


def _sb3_episode(model, env: GridNavEnv, obs: np.ndarray):
    """Drive ``env`` from ``obs`` with the sb3-contrib model's own predict (its LSTM state
    carried, reset at the start): (actions, logits (T, 8) log-softmaxed, values (T,), the obs)."""
    from sb3_contrib.common.recurrent.type_aliases import RNNStates

    pol = model.policy
    zeros = lambda: np.zeros((pol.lstm_actor.num_layers, 1, pol.lstm_actor.hidden_size), dtype=np.float32)  # noqa: E731
    state = None
    pi = vf = (torch.as_tensor(zeros()), torch.as_tensor(zeros()))
    start = np.array([True])
    actions, logits, values, seen = [], [], [], []
    done = False
    while not done:
        o = torch.as_tensor(obs[None])
        with torch.no_grad():
            dist, _ = pol.get_distribution(o, pi, torch.as_tensor(start, dtype=torch.float32))
            _, v, _, states = pol.forward(o, RNNStates(pi, vf), torch.as_tensor(start, dtype=torch.float32),
                                          deterministic=True)
        a, state = model.predict(obs[None], state=state, episode_start=start, deterministic=True)
        logits.append(dist.distribution.logits[0].numpy())
        values.append(float(v[0, 0]))
        pi, vf = states.pi, states.vf
        actions.append(int(a[0]))
        seen.append(obs)
        obs, _, term, trunc, _ = env.step(int(a[0]))
        done = term or trunc
        start = np.array([False])
    return actions, np.array(logits), np.array(values), np.array(seen)


def test_recurrent_reload_acts_as_the_trained_model_over_whole_episodes(recurrent):
    res, out = recurrent
    meta = json.loads((out / META).read_text())
    assert meta["recurrent"] == {"lstm_hidden": 16, "lstm_layers": 1} and meta["masked"] is False
    assert meta["info"]["algo"] == "recurrent-ppo" and sorted(p.name for p in out.iterdir()) == [META, WEIGHTS]
    net, _ = load_policy(out)
    assert isinstance(net, RecurrentPolicyNet)
    env = GridNavEnv(**ENV3)
    lengths, carried = [], False
    for episode in range(3):
        obs, _ = env.reset(seed=40 + episode)
        want, logits, values, seen = _sb3_episode(res.model, env, obs)
        h = net.initial_state(1)
        hv = net.initial_state(1)
        for t, o in enumerate(seen):
            lg, h_next = net.step(o[None], h)
            v, hv = net.value(o[None], hv)
            got, _ = net.act(o[None], h)
            assert int(got[0]) == want[t], (episode, t)
            np.testing.assert_allclose(torch.log_softmax(torch.as_tensor(lg), 1)[0].numpy(), logits[t], atol=1e-5)
            np.testing.assert_allclose(v[0], values[t], atol=1e-5)
            stateless, _ = net.step(o[None], net.initial_state(1))
            carried |= not np.allclose(stateless, lg, atol=1e-4)  # the state really enters the logits
            h = h_next
        lengths.append(len(seen))
    assert carried and sum(lengths) > 30, lengths


def test_recurrent_policy_in_the_lockstep_loop_matches_the_model_episode_by_episode(recurrent):
    """The evaluation loop steps 6 episodes in lockstep; each replays exactly as the sb3 model
    driving that world alone (its own LSTM state per episode, zero at its start)."""
    res, out = recurrent
    pol = RLPolicy.load(out)
    assert isinstance(pol, RecurrentRLPolicy) and pol.memoryless is False
    world = GridNavEnv(**ENV3).config.world_config
    cfg = EvalConfig(on_collision="stay")
    summary, eps = evaluate(pol, world, worlds=6, seed=5, config=cfg)
    assert all(e.loop_window == 0 for e in eps)  # memory: the loop rule never applies
    for e in eps:
        env = GridNavEnv(**{**ENV3, "max_steps": len(e.actions)})
        obs, _ = env.reset(options={"world": e.world})
        want, _, _, _ = _sb3_episode(res.model, env, obs)
        assert e.actions == want[:len(e.actions)], e.world.start
    # the same worlds one at a time (not in lockstep): the same moves, the state is per episode
    alone = run_episodes(RLPolicy.load(out), [e.world for e in eps], cfg, lockstep=False)
    assert [e.actions for e in alone] == [e.actions for e in eps]
    assert sum(e.steps for e in eps) > 30


def test_recurrent_policy_scored_by_the_cli(recurrent, tmp_path):
    from gridnav.app.cli import main

    _, out = recurrent
    assert main(["evaluate", "--policy", str(out), "--worlds", "5", "--walls", "3", "--seed", "2",
                 "--json", str(tmp_path / "m.json")]) == 0
    got = json.loads((tmp_path / "m.json").read_text())
    want, _ = evaluate(RLPolicy.load(out), WorldConfig(wall_count=3), worlds=5, seed=2)
    keys = ("success_rate", "spl", "collision_rate", "mean_steps")
    assert [got[k] for k in keys] == [want[k] for k in keys]


def test_cli_trains_recurrent_ppo(tmp_path, capsys):
    from gridnav.app.cli import main

    out = tmp_path / "r"
    assert main(["rl", "--algo", "recurrent-ppo", "--mask", "--steps", "256", "--walls", "3", "--out", str(out)]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["algo"] == "recurrent-ppo" and line["masked"] is True and line["steps"] >= 256
    meta = json.loads((out / META).read_text())
    assert meta["masked"] is True and meta["recurrent"]["lstm_hidden"] == default_config("recurrent-ppo").lstm_hidden


def test_recurrent_ppo_on_the_physics_env_reloads_and_is_scored_in_physics(tmp_path):
    """recurrent-ppo on gridnav/PhysicsNav-v0: the reloaded net acts as the model over a whole
    physics episode, and `gridnav evaluate --backend physics` drives it (the library's numbers)."""
    import gymnasium

    import physics  # noqa: F401 (registers the physics env and backend)
    from gridnav.app.cli import main

    env = {"features": "dist+dir", "max_steps": 25, "end_on_collision": False}
    res = train(RLConfig(algo="recurrent-ppo", env_id=PHYSICS_ENV_ID, env=env, steps=128, lstm_hidden=8, **TINY))
    out = res.save(tmp_path / "rec")
    net, meta = load_policy(out)
    assert meta["env"] == PHYSICS_ENV_ID and isinstance(net, RecurrentPolicyNet)
    penv = gymnasium.make(PHYSICS_ENV_ID, **env).unwrapped
    obs, _ = penv.reset(seed=4)
    want, logits, _, seen = _sb3_episode(res.model, penv, obs)
    h = net.initial_state(1)
    for t, o in enumerate(seen):
        (got,), h = net.act(o[None], h)
        assert got == want[t], t
    assert len(seen) == 25
    assert main(["evaluate", "--policy", str(out), "--backend", "physics", "--worlds", "3", "--seed", "1",
                 "--json", str(tmp_path / "m.json")]) == 0
    got = json.loads((tmp_path / "m.json").read_text())
    lib, _ = evaluate(RLPolicy.load(out), WorldConfig(diagonal="no-corner-cut"), worlds=3, seed=1,
                      config=EvalConfig(backend="physics"))
    assert [got[k] for k in ("success_rate", "spl", "mean_steps")] == [lib[k] for k in ("success_rate", "spl", "mean_steps")]


# ----------------------------------------------------------------------------- masking


def _legal_by_world(world, cell, diagonal) -> np.ndarray:
    """(8,) the moves a fresh grid backend makes without a collision from ``cell``."""
    ok = []
    for a in range(8):
        b = GridBackend(world, diagonal)
        b.reset(cell)
        ok.append(b.step(a).status != "collision")
    return np.array(ok)


@pytest.mark.parametrize("diagonal", ["free", "no-corner-cut"])
def test_env_action_masks_are_the_moves_that_do_not_collide(diagonal):
    """GridNavEnv.action_masks() and the native vector env's, along random episodes on 3-wall
    worlds, equal the moves the grid lets through (checked by stepping a fresh backend)."""
    kw = {**ENV3, "diagonal": diagonal, "max_steps": 30}
    env = GridNavEnv(**kw)
    venv = NativeVecEnv(3, kw, seed=11, masks=(8, int(diagonal == "no-corner-cut")))
    venv.reset()
    rng = np.random.default_rng(0)
    blocked = 0
    for episode in range(6):
        env.reset(seed=episode)
        for _ in range(30):
            m = env.action_masks()
            want = _legal_by_world(env.world, env.cell, diagonal)
            assert np.array_equal(m, want), (env.cell, m, want)
            blocked += int((~m).sum())
            _, _, term, trunc, _ = env.step(int(rng.integers(8)))
            if term or trunc:
                break
    for _ in range(40):
        m = np.stack(venv.env_method("action_masks"))
        assert m.shape == (3, 8) and np.array_equal(m, venv.action_masks())
        for i, w in enumerate(venv.venv.worlds):
            assert np.array_equal(m[i], _legal_by_world(w, tuple(int(v) for v in venv.venv.cells[i]), diagonal))
        venv.step(rng.integers(8, size=3))
    assert blocked > 20 and venv.has_attr("action_masks")
    assert not NativeVecEnv(1, kw).has_attr("action_masks")


def _collisions(policy, worlds=40):
    _, eps = evaluate(policy, WorldConfig(wall_count=3), worlds=worlds, seed=9, config=EvalConfig(on_collision="stay", loop_window=0))
    return sum(s == "collision" for e in eps for s in e.statuses), sum(e.steps for e in eps)


@pytest.mark.parametrize("which", ["ppo", "recurrent-ppo"])
def test_a_masked_policy_never_attempts_a_move_its_rays_show_blocked(masked, which, tmp_path):
    """Over every step of 40 random 3-wall worlds (collisions do not end episodes), a masked
    policy's moves never collide (on the grid a move collides exactly when the rays show it
    blocked); the same weights unmasked collide many times (the test can fail)."""
    if which == "ppo":
        res, out = masked
    else:
        res = train(RLConfig(algo="recurrent-ppo", mask=True, env=ENV3, steps=128, lstm_hidden=8, **TINY))
        out = res.save(tmp_path / "rec")
    assert json.loads((out / META).read_text())["masked"] is True
    hits, steps = _collisions(RLPolicy.load(out))
    assert hits == 0 and steps > 1000, (hits, steps)
    shutil.copytree(out, tmp_path / "off")
    meta = json.loads((tmp_path / "off" / META).read_text())
    (tmp_path / "off" / META).write_text(json.dumps({**meta, "masked": False}))
    hits_off, steps_off = _collisions(RLPolicy.load(tmp_path / "off"))
    assert hits_off > 20, (hits_off, steps_off)


def test_masked_ppo_reload_acts_as_maskable_ppo_predict(masked):
    res, out = masked
    net, _ = load_policy(out)
    env = GridNavEnv(**ENV3)
    rng = np.random.default_rng(1)
    obs, masks = [], []
    o, _ = env.reset(seed=3)
    for _ in range(300):
        obs.append(o)
        masks.append(env.action_masks())
        o, _, term, trunc, _ = env.step(int(rng.integers(8)))
        if term or trunc:
            o, _ = env.reset()
    obs, masks = np.array(obs), np.array(masks)
    want, _ = res.model.predict(obs, action_masks=masks, deterministic=True)
    assert np.array_equal(net.act(obs, masks), want)
    assert (~masks).any() and not np.array_equal(net.act(obs), want)  # the masks change moves here


def test_masked_ppo_trains_on_the_physics_env():
    """MaskablePPO on gridnav/PhysicsNav-v0 (its masks from the rays, no-corner-cut): the native
    vector env and SB3's DummyVecEnv of scalar envs both answer action_masks()."""
    import physics  # noqa: F401 (registers the physics env)

    env = {"features": "dist+dir", "max_steps": 20}
    for vec in ("native", "sb3"):
        res = train(RLConfig(algo="ppo", mask=True, env_id=PHYSICS_ENV_ID, env=env, steps=128, vec_env=vec, **TINY))
        assert res.net.masked and res.steps_done >= 128
        assert res.model.get_env().has_attr("action_masks")


def test_mask_settings_refused():
    for kw in ({"algo": "dqn", "mask": True}, {"algo": "ppo", "mask": True, "env": {"features": "patch"}},
               {"algo": "ppo", "mask": "yes"}, {"algo": "recurrent-ppo", "lstm_hidden": 0},
               {"algo": "recurrent-ppo", "lstm_layers": 5}):
        with pytest.raises(ConfigError):
            RLConfig(**kw)
    with pytest.raises(ConfigError):
        RLConfig(algo="recurrent-ppo", env_id="gridnav/PhysicsNavContinuous-v0")


# ----------------------------------------------------------------------------- bad folders


@pytest.fixture(scope="module")
def rec_folder(tmp_path_factory):
    """A valid recurrent folder (an untrained 10-input, 16-unit LSTM, 16-wide heads)."""
    torch.manual_seed(0)
    net = RecurrentPolicyNet(10, 16, 1, (16,), masked=True)
    for p in net.parameters():
        torch.nn.init.normal_(p, std=0.3)
    return save_policy(net, tmp_path_factory.mktemp("r") / "rec", {"features": "dist+dir"}, {"algo": "recurrent-ppo"})


def _state(edit):  # the folder's tensors, edited
    return _weights(_state_at(edit))


def _nan(state):
    state["lstm_actor.weight_hh_l0"][3, 2] = float("nan")


REC_CASES = {  # id -> (tamper, words in the one line)
    "lstm-hidden-not-the-weights": (_meta(lambda m: m["recurrent"].update(lstm_hidden=32)), [WEIGHTS, "other tensors"]),
    "lstm-layers-not-the-weights": (_meta(lambda m: m["recurrent"].update(lstm_layers=2)), [WEIGHTS, "other tensors"]),
    "lstm-hidden-10**6": (_meta(lambda m: m["recurrent"].update(lstm_hidden=10**6)), ["recurrent", "lstm_hidden"]),
    "lstm-layers-5": (_meta(lambda m: m["recurrent"].update(lstm_layers=5)), ["recurrent", "lstm_layers"]),
    "lstm-hidden-a-float": (_meta(lambda m: m["recurrent"].update(lstm_hidden=16.0)), ["recurrent"]),
    "recurrent-missing-a-key": (_meta(lambda m: m["recurrent"].pop("lstm_layers")), ["recurrent"]),
    "recurrent-a-list": (_meta(lambda m: m.update(recurrent=[16, 1])), ["recurrent"]),
    "recurrent-dropped": (_meta(lambda m: m.update(recurrent=None)), [WEIGHTS, "other tensors"]),
    "masked-a-string": (_meta(lambda m: m.update(masked="yes")), ["masked"]),
    "recurrent-box": (_meta(lambda m: m.update(kind="box", squash="tanh", n_out=2)), ["kind"]),
    "weights-nan": (_state(_nan), [WEIGHTS, "NaN"]),
    "weights-missing-a-key": (_state(lambda s: s.pop("lstm_critic.weight_ih_l0")), [WEIGHTS, "other tensors"]),
    "weights-extra-key": (_state(lambda s: s.update(extra=torch.zeros(3))), [WEIGHTS, "other tensors"]),
    "weights-float64": (_state(lambda s: s.update({k: v.double() for k, v in s.items()})), [WEIGHTS]),
}


@pytest.mark.parametrize("case", REC_CASES, ids=list(REC_CASES))
def test_a_tampered_recurrent_folder_is_refused_in_one_line(rec_folder, tmp_path, capsys, case):
    refused_tampered(capsys, tmp_path, rec_folder, *REC_CASES[case], load=load_policy)


def test_the_untampered_recurrent_folder_loads_and_scores(rec_folder, tmp_path):
    from gridnav.app.cli import main

    net, meta = load_policy(rec_folder)
    assert isinstance(net, RecurrentPolicyNet) and net.masked and meta["recurrent"]["lstm_hidden"] == 16
    assert main(["evaluate", "--policy", str(rec_folder), "--worlds", "3", "--json", str(tmp_path / "e.json")]) == 0


def test_a_folder_of_an_older_gridnav_without_the_new_fields_still_loads(rec_folder, tmp_path):
    from gridnav.rl.policy import PolicyNet

    d = save_policy(PolicyNet(10, (16,), "tanh"), tmp_path / "old", {"features": "dist+dir"}, {"algo": "ppo"})
    meta = json.loads((d / META).read_text())
    del meta["masked"], meta["recurrent"]
    (d / META).write_text(json.dumps(meta))
    net, meta = load_policy(d)
    assert not net.masked and meta["recurrent"] is None and type(RLPolicy.load(d)) is RLPolicy


@pytest.mark.parametrize("argv,words", [
    (["--algo", "dqn", "--mask"], ["mask", "dqn"]),
    (["--algo", "recurrent-ppo", "--env", "gridnav/PhysicsNavContinuous-v0"], ["recurrent-ppo", "Box"]),
], ids=["mask-with-dqn", "recurrent-on-a-box-env"])
def test_cli_refuses_bad_rl_settings_in_one_line(tmp_path, capsys, argv, words):
    refused(capsys, ["rl", *argv, "--steps", 64, "--out", tmp_path / "o"], words, [], [tmp_path / "o"])
