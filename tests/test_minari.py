"""gridnav episodes as Minari datasets: `gridnav minari` (export), `gridnav train --data
minari:NAME` and gridnav.minari_data.to_table (import), round trips against re-runs of the
environments, behaviour cloning from Minari against the same episodes in Parquet, and bad input.

Every dataset lives under tmp_path: MINARI_DATASETS_PATH is set for each test, so nothing
touches ~/.minari. Minari's DataCollector needs jax (``minari[create]``), which gridnav does
not install, so the foreign datasets here are made with ``minari.create_dataset_from_buffers``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

minari = pytest.importorskip("minari")

from minari.data_collector.episode_buffer import EpisodeBuffer  # noqa: E402

import physics  # noqa: E402,F401
from gridnav.app.cli import main  # noqa: E402
from gridnav.dataset import expert_path, load_dataset, save_dataset  # noqa: E402
from gridnav.directions import closest_to_bearing  # noqa: E402
from gridnav.envs import CONTINUOUS_ENV_ID, GRID_ENV_ID  # noqa: E402
from gridnav.errors import ConfigError, DatasetError  # noqa: E402
from gridnav.evaluate import EvalConfig, ExpertPolicy, run_episodes  # noqa: E402
from gridnav.minari_data import episode_seed, export, load, record, to_table  # noqa: E402
from gridnav.policies import MappingPolicy  # noqa: E402
from gridnav.sensors import goal_features, grid_sensors  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NAME = "gridnav/GridNav-expert-v0"


def run_main(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")) if folder.exists() else []


@pytest.fixture
def mds(tmp_path, monkeypatch) -> Path:
    """The Minari datasets folder of this test (not created)."""
    root = tmp_path / "mds"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


@pytest.fixture(scope="module")
def grid_export(tmp_path_factory):
    """200 expert episodes of GridNav-v0 (2 walls), exported by the command: (root, name)."""
    root = tmp_path_factory.mktemp("grid") / "mds"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(root))
        rc = main(["minari", "--env", GRID_ENV_ID, "--walls", "2", "--episodes", "200", "--policy", "expert",
                   "--name", NAME])
    assert rc == 0
    return root


def _expert_rerun(seed: int):
    """Episode ``seed`` of GridNav-v0 (2 walls) re-run with an expert written here from the env's
    own infos: the optimal move closest to the goal bearing. Its observations, actions, rewards,
    ends, infos and the dataset rows (from the env's state, not from the observations)."""
    env = gym.make(GRID_ENV_ID, walls=2)
    obs, info = env.reset(seed=seed)
    u = env.unwrapped
    out = {"obs": [obs], "actions": [], "rewards": [], "ends": [], "masks": [info["optimal_actions"]], "rows": []}
    done = False
    while not done:
        (x, y), (gx, gy) = u.cell, u.world.goal
        dist, bear = goal_features(x, y, gx, gy)
        a = int(closest_to_bearing(np.array([info["optimal_actions"]]), np.array([bear]))[0])
        out["rows"].append({"position_x": x, "position_y": y,
                            **{f"sensor_{i}": v for i, v in enumerate(grid_sensors(u.world.occupancy, [(x, y)])[0])},
                            "distance_to_goal": float(dist), "goal_direction": float(bear), "action": a,
                            "optimal_actions": info["optimal_actions"]})
        obs, r, term, trunc, info = env.step(a)
        done = term or trunc
        out["obs"].append(obs), out["actions"].append(a), out["rewards"].append(r)
        out["ends"].append((term, trunc)), out["masks"].append(info["optimal_actions"])
    out["world"] = u.world
    return out


# ----------------------------------------------------------------------------- the grid round trip

def test_grid_export_equals_a_rerun_of_the_env_and_recovers_it(grid_export, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(grid_export))
    ds = minari.load_dataset(NAME)
    assert ds.total_episodes == 200 and ds.id == NAME
    meta = ds.storage.metadata
    assert meta["data_format"] == "arrow" and meta["minari_version"] == minari.__version__
    assert meta["author"] == {"gridnav"} and meta["algorithm_name"] == "gridnav expert"
    assert meta["description"] == f"200 episodes of gridnav's expert policy in {GRID_ENV_ID}"
    assert "code_permalink" not in meta
    assert ds.env_spec.id == GRID_ENV_ID and ds.env_spec.kwargs == {"walls": 2}
    assert json.loads(meta["eval_env_spec"]) == json.loads(meta["env_spec"])
    seeds = [m["seed"] for m in ds.storage.get_episode_metadata(range(200))]
    assert seeds == [episode_seed(0, i) for i in range(200)] and len(set(seeds)) == 200
    steps = 0
    for i, ep in enumerate(ds.iterate_episodes()):
        want = _expert_rerun(seeds[i])
        np.testing.assert_array_equal(ep.observations, np.stack(want["obs"]))
        np.testing.assert_array_equal(ep.actions, want["actions"])
        np.testing.assert_array_equal(ep.rewards, want["rewards"])
        np.testing.assert_array_equal(np.column_stack([ep.terminations, ep.truncations]), want["ends"])
        np.testing.assert_array_equal(ep.infos["optimal_actions"], want["masks"])
        assert ep.infos["is_success"][-1] and ep.terminations[-1]  # the expert always arrives
        cells = [tuple(c) for c in ep.infos["cell"]]  # the bearing expert's own path in that world
        assert cells == expert_path(want["world"], "bearing", "free")
        steps += len(ep)
    assert ds.total_steps == steps
    for eval_env in (False, True):
        env = ds.recover_environment(eval_env=eval_env)
        assert env.spec.id == GRID_ENV_ID and env.unwrapped.config.walls == 2
        ep = ds[7]
        obs, _ = env.reset(seed=seeds[7])
        np.testing.assert_array_equal(obs, ep.observations[0])
        obs, r, *_ = env.step(ep.actions[0])
        np.testing.assert_array_equal(obs, ep.observations[1])
        assert r == ep.rewards[0]


def _trained(capsys, data, out: Path) -> dict:
    rc, _, err = run_main(capsys, "train", "--data", data, "--model", "rf", "--param", "n_estimators=20",
                          "--out", out)
    assert rc == 0, err
    rc, _, err = run_main(capsys, "evaluate", "--policy", out, "--worlds", 200, "--walls", 2,
                          "--json", out.parent / f"{out.name}.json")
    assert rc == 0, err
    return json.loads((out.parent / f"{out.name}.json").read_text())


def test_behaviour_cloning_from_minari_equals_the_same_episodes_in_parquet(grid_export, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(grid_export))
    ds = minari.load_dataset(NAME)
    rows = []
    for i, m in enumerate(ds.storage.get_episode_metadata(range(ds.total_episodes))):
        rows += [{"run_id": i, **r} for r in _expert_rerun(m["seed"])["rows"]]
    want = pd.DataFrame(rows)
    want.insert(0, "timestamp", np.arange(len(want)))
    parquet = save_dataset(want, tmp_path / "same.parquet")
    got = to_table(load(NAME))
    assert got.equals(load_dataset(parquet))  # the table `generate` makes: same columns, dtypes, bits
    a = _trained(capsys, f"minari:{NAME}", tmp_path / "from_minari")
    b = _trained(capsys, parquet, tmp_path / "from_parquet")
    for x, y in ((a, b), (b, a)):
        lo, hi = y["success_rate_ci"]
        assert lo <= x["success_rate"] <= hi
    assert a["success_rate"] == b["success_rate"] > 0.5
    manifest = json.loads((tmp_path / "from_minari" / "manifest.json").read_text())
    assert manifest["train_config"]["data"] == f"minari:{NAME}"


# ----------------------------------------------------------------------------- the other policies

def test_mapping_and_a_model_drive_the_env_as_evaluate_drives_them(tmp_path, mds, capsys):
    rc, _, err = run_main(capsys, "minari", "--env", GRID_ENV_ID, "--walls", 3, "--episodes", 25,
                          "--policy", "mapping", "--name", "gridnav/GridNav-mapping-v0", "--seed", 5)
    assert rc == 0, err
    ds = load("gridnav/GridNav-mapping-v0")
    env = gym.make(GRID_ENV_ID, walls=3)
    compared = 0
    for ep, m in zip(ds.iterate_episodes(), ds.storage.get_episode_metadata(range(25))):
        env.reset(seed=m["seed"])
        world = env.unwrapped.world
        (ref,) = run_episodes(MappingPolicy(), [world], EvalConfig(), seed=0, first_index=0)
        k = min(len(ep), len(ref.actions))
        assert list(ep.actions[:k]) == ref.actions[:k] and k > 0
        if ref.outcome == "success" and ep.infos["is_success"][-1]:
            assert len(ep) == len(ref.actions)
            compared += 1
    assert compared >= 20
    # a model folder: the DIR form of --policy
    rc, _, err = run_main(capsys, "generate", "--runs", 60, "--walls", 3, "--out", tmp_path / "d.parquet")
    assert rc == 0, err
    rc, _, err = run_main(capsys, "train", "--data", tmp_path / "d.parquet", "--model", "logreg",
                          "--out", tmp_path / "m")
    assert rc == 0, err
    rc, _, err = run_main(capsys, "minari", "--env", GRID_ENV_ID, "--walls", 3, "--episodes", 8,
                          "--policy", tmp_path / "m", "--name", "gridnav/GridNav-logreg-v0")
    assert rc == 0, err
    from gridnav.app.args import load_policy

    policy = load_policy(str(tmp_path / "m"))
    assert ds.storage.metadata["algorithm_name"] == "gridnav mapping"
    for ep, m in zip(load("gridnav/GridNav-logreg-v0").iterate_episodes(),
                     load("gridnav/GridNav-logreg-v0").storage.get_episode_metadata(range(8))):
        env.reset(seed=m["seed"])
        (ref,) = run_episodes(policy, [env.unwrapped.world], EvalConfig(loop_window=0))
        k = min(len(ep), len(ref.actions))
        assert list(ep.actions[:k]) == ref.actions[:k] and k > 0


# ----------------------------------------------------------------------------- the continuous env

def test_continuous_expert_round_trip_and_recovered_env(mds, capsys):
    name = "gridnav/PhysicsNavContinuous-expert-v0"
    rc, out, err = run_main(capsys, "minari", "--env", CONTINUOUS_ENV_ID, "--episodes", 6, "--policy", "expert",
                            "--name", name)
    assert rc == 0, err
    assert "6 episodes" in out and "expert-drive" in out
    ds = minari.load_dataset(name)
    assert ds.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    env = gym.make(CONTINUOUS_ENV_ID)
    for i, ep in enumerate(ds.iterate_episodes()):
        obs, _ = env.reset(seed=episode_seed(0, i))
        u = env.unwrapped
        drive = physics.ExpertDrive()
        drive.reset([u.world], "no-corner-cut")
        np.testing.assert_array_equal(obs, ep.observations[0])
        for k in range(len(ep)):
            a = drive.command(obs[None], np.zeros(1, np.int64), np.array([u.position])).astype(np.float32)[0]
            np.testing.assert_array_equal(a, ep.actions[k])
            obs, r, term, trunc, info = env.step(a)
            np.testing.assert_array_equal(obs, ep.observations[k + 1])
            assert (r, term, trunc, info["sim_time"]) == (ep.rewards[k], ep.terminations[k], ep.truncations[k],
                                                          ep.infos["sim_time"][k + 1])
            np.testing.assert_array_equal(u.position, ep.infos["position"][k + 1])
        assert ep.infos["is_success"][-1]
    rec = ds.recover_environment()
    obs, _ = rec.reset(seed=episode_seed(0, 2))
    np.testing.assert_array_equal(obs, ds[2].observations[0])
    obs, *_ = rec.step(ds[2].actions[0])
    np.testing.assert_array_equal(obs, ds[2].observations[1])
    rc, _, err = run_main(capsys, "train", "--data", f"minari:{name}", "--model", "rf", "--out", mds.parent / "m")
    assert rc == 2 and err.count("\n") == 1 and "velocity commands" in err
    assert not (mds.parent / "m").exists()


# ----------------------------------------------------------------------------- reproducibility, layout

def test_same_seed_same_dataset_file_for_file_other_seed_other_episodes(tmp_path, mds, capsys):
    def files(root: Path) -> dict:
        folder = root / "gridnav" / "g-v0"
        return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}

    for out, s in (("a", 3), ("b", 3), ("c", 4)):
        rc, _, err = run_main(capsys, "minari", "--env", GRID_ENV_ID, "--episodes", 30, "--policy", "expert",
                              "--name", "gridnav/g-v0", "--seed", s, "--out", tmp_path / out)
        assert rc == 0, err
    a, b, c = files(tmp_path / "a"), files(tmp_path / "b"), files(tmp_path / "c")
    assert a == b and len(a) == 1 + 2 * 30
    assert all(a[f"data/{i}/part-0.arrow"] != c[f"data/{i}/part-0.arrow"] for i in range(30))
    assert not mds.exists() and _files(tmp_path / "a") == _files(tmp_path / "c")  # --out, not the default


def test_the_episode_writer_matches_minaris_own(mds):
    env = gym.make(GRID_ENV_ID, walls=1)
    ours, _ = export("gridnav/ours-v0", env, ExpertPolicy(), 12, seed=2)
    buffers = [EpisodeBuffer(seed=ep.seed, observations=list(ep.observations), actions=list(ep.actions),
                             rewards=list(ep.rewards), terminations=list(ep.terminations),
                             truncations=list(ep.truncations), infos=ep.infos)
               for ep in record(env, ExpertPolicy(), 12, seed=2)]
    theirs = minari.create_dataset_from_buffers("gridnav/theirs-v0", buffers, env=env, data_format="arrow",
                                                algorithm_name="x", author="x", author_email="x",
                                                code_permalink="x", description="x", eval_env=env.spec)
    mine = load("gridnav/ours-v0")
    assert ours == mds / "gridnav" / "ours-v0"
    assert mine.total_steps == theirs.total_steps and mine.observation_space == theirs.observation_space
    for x, y in zip(mine.iterate_episodes(), theirs.iterate_episodes(), strict=True):
        for field in ("observations", "actions", "rewards", "terminations", "truncations"):
            np.testing.assert_array_equal(getattr(x, field), getattr(y, field))
        assert x.infos.keys() == y.infos.keys()
        for key in x.infos:
            np.testing.assert_array_equal(x.infos[key], y.infos[key])
    seeds = [m["seed"] for m in mine.storage.get_episode_metadata(range(12))]
    assert seeds == [m["seed"] for m in theirs.storage.get_episode_metadata(range(12))]
    assert (ours / "data" / "0" / "part-0.arrow").read_bytes()[:6] == b"ARROW1"


def test_to_table_refuses_observations_without_the_goal_bearing(tmp_path):
    for features in ("dist", "patch"):
        export(f"gridnav/{features}-v0", gym.make(GRID_ENV_ID, features=features), ExpertPolicy(), 2, root=tmp_path)
        with pytest.raises(DatasetError, match=f"its observations are '{features}'"):
            to_table(load(f"gridnav/{features}-v0", tmp_path))
    export("gridnav/sincos-v0", gym.make(GRID_ENV_ID, features="dist+dir-sincos"), ExpertPolicy(), 9, root=tmp_path)
    export("gridnav/dir-v0", gym.make(GRID_ENV_ID), ExpertPolicy(), 9, root=tmp_path)
    assert to_table(load("gridnav/sincos-v0", tmp_path)).equals(to_table(load("gridnav/dir-v0", tmp_path)))


# ----------------------------------------------------------------------------- bad input

def _cartpole() -> None:
    """A Minari dataset of CartPole-v1 (random moves), as Minari itself writes one, under
    $MINARI_DATASETS_PATH."""
    env = gym.make("CartPole-v1")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    b = {"observations": [obs], "actions": [], "rewards": [], "terminations": [], "truncations": []}
    for _ in range(10):
        a = int(rng.integers(2))
        obs, r, term, trunc, _ = env.step(a)
        for k, v in zip(b, (obs, a, r, term, trunc)):
            b[k].append(v)
    minari.create_dataset_from_buffers("cartpole/random-v0", [EpisodeBuffer(seed=0, **b)], env="CartPole-v1",
                                       data_format="arrow", algorithm_name="random", author="x", author_email="x",
                                       code_permalink="x", description="x", eval_env="CartPole-v1")


def _tamper(data: Path, how: str) -> None:
    meta = data / "metadata.json"
    edit = lambda **kw: meta.write_text(json.dumps({**json.loads(meta.read_text()), **kw}))  # noqa: E731
    if how == "no arrow file":
        (data / "3" / "part-0.arrow").unlink()
    elif how == "no episode metadata":
        (data / "4" / "metadata.json").unlink()
    elif how == "no metadata":
        meta.unlink()
    elif how == "truncated arrow":
        f = data / "5" / "part-0.arrow"
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    elif how == "arrow cut to its header":
        f = data / "1" / "part-0.arrow"
        f.write_bytes(f.read_bytes()[:8])
    elif how == "metadata not json":
        meta.write_text(meta.read_text()[:-7])
    elif how == "more steps in metadata":
        edit(total_steps=json.loads(meta.read_text())["total_steps"] + 1)
    elif how == "fewer episodes in metadata":
        edit(total_episodes=5)
    elif how == "no episode folder":
        import shutil

        shutil.rmtree(data / "6")
    elif how == "hdf5 in metadata":
        edit(data_format="hdf5")
    elif how == "huge count in metadata":
        edit(total_episodes=10**15)
    elif how == "renamed in metadata":
        edit(dataset_id="gridnav/other-v0")
    elif how == "env spec of cartpole":
        edit(env_spec=gym.spec("CartPole-v1").to_json())
    elif how == "observation space shrunk":
        space = json.loads(json.loads(meta.read_text())["observation_space"])
        space.update(shape=[9], low=space["low"][:9], high=space["high"][:9])
        edit(observation_space=json.dumps(space))
    elif how == "an episode's cells moved":
        import pyarrow as pa
        import pyarrow.ipc as ipc

        f = data / "2" / "part-0.arrow"
        t = ipc.open_file(pa.memory_map(str(f))).read_all()
        infos = t.column("infos").combine_chunks()
        cell = infos.field("cell")
        moved = pa.FixedSizeListArray.from_arrays(pa.array(np.asarray(cell.flatten()) + 1), type=cell.type)
        fields = [moved if infos.type.field(i).name == "cell" else infos.field(i) for i in range(infos.type.num_fields)]
        new = pa.StructArray.from_arrays(fields, fields=list(infos.type))
        t = t.set_column(t.schema.get_field_index("infos"), "infos", new)
        with ipc.new_file(str(f), t.schema) as w:
            w.write_table(t)
    else:
        raise AssertionError(how)


TAMPERS = ["no arrow file", "no episode metadata", "no metadata", "truncated arrow", "arrow cut to its header",
           "metadata not json", "more steps in metadata", "fewer episodes in metadata", "no episode folder",
           "hdf5 in metadata", "huge count in metadata", "renamed in metadata",
           "env spec of cartpole", "observation space shrunk", "an episode's cells moved"]


@pytest.mark.parametrize("how", TAMPERS)
def test_a_tampered_dataset_is_one_line_and_nothing_is_written(how, tmp_path, mds, capsys):
    export(NAME, gym.make(GRID_ENV_ID), ExpertPolicy(), 8, root=mds)
    _tamper(mds / NAME / "data", how)
    before = _files(tmp_path)
    rc, out, err = run_main(capsys, "train", "--data", f"minari:{NAME}", "--model", "rf", "--out", tmp_path / "m",
                            "--json", tmp_path / "s.json")
    assert rc == 2 and out == "" and err.count("\n") == 1, err
    assert err.startswith(f"gridnav: error: minari:{NAME}: ") and "Traceback" not in err
    assert _files(tmp_path) == before
    with pytest.raises(DatasetError):
        to_table(load(NAME, mds))


def test_foreign_and_missing_datasets_and_bad_names_are_refused(tmp_path, mds, capsys):
    _cartpole()
    assert minari.load_dataset("cartpole/random-v0").total_steps == 10  # a dataset Minari reads
    before = _files(tmp_path)
    cases = {"minari:cartpole/random-v0": "is a dataset of 'CartPole-v1'",
             "minari:gridnav/none-v0": "no Minari dataset at",
             "minari:bad name": "'bad name' is not allowed; expected a Minari dataset id",
             "minari:gridnav/x": "'gridnav/x' is not allowed"}
    for data, want in cases.items():
        rc, out, err = run_main(capsys, "train", "--data", data, "--model", "rf", "--out", tmp_path / "m")
        assert rc == 2 and out == "" and err.count("\n") == 1 and want in err, err
    assert _files(tmp_path) == before
    # a GridNav-v0 dataset that Minari's own writer made without the cells in its infos
    env = gym.make(GRID_ENV_ID)
    buffers = [EpisodeBuffer(seed=ep.seed, observations=list(ep.observations), actions=list(ep.actions),
                             rewards=list(ep.rewards), terminations=list(ep.terminations),
                             truncations=list(ep.truncations),
                             infos={"optimal_actions": ep.infos["optimal_actions"]})
               for ep in record(env, ExpertPolicy(), 3)]
    minari.create_dataset_from_buffers("gridnav/nocell-v0", buffers, env=env, data_format="arrow",
                                       algorithm_name="x", author="x", author_email="x", code_permalink="x",
                                       description="x", eval_env=env.spec)
    with pytest.raises(DatasetError, match="its infos lack 'cell'"):
        to_table(load("gridnav/nocell-v0"))


@pytest.mark.parametrize("argv, want", [
    (["--name", "bad name"], "--name: 'bad name' is not allowed"),
    (["--name", "gridnav/x"], "--name: 'gridnav/x' is not allowed"),
    (["--name", "../up-v0"], "--name: '../up-v0' is not allowed"),
    (["--name", "gridnav/a-v0", "--env", "CartPole-v1"], "--env: 'CartPole-v1' is not a gridnav environment"),
    (["--name", "gridnav/a-v0", "--env", CONTINUOUS_ENV_ID, "--policy", "mapping"],
     "expected a velocity-command policy"),
    (["--name", "gridnav/a-v0", "--policy", "nowhere/"], "--policy: 'nowhere/' is not expert"),
    (["--name", "gridnav/a-v0", "--episodes", "0"], "--episodes"),
])
def test_minari_refuses_bad_flags_in_one_line_and_writes_nothing(argv, want, tmp_path, mds, capsys):
    flags = {"--env": GRID_ENV_ID, "--policy": "expert", "--episodes": "3"}
    for k, v in zip(argv[::2], argv[1::2]):
        flags[k] = v
    before = _files(tmp_path)
    rc, out, err = run_main(capsys, "minari", *[x for kv in flags.items() for x in kv])
    assert rc == 2 and out == "" and err.count("\n") == 1 and want in err, err
    assert _files(tmp_path) == before and not mds.exists()


def test_an_existing_dataset_is_kept_unless_forced(mds, capsys):
    argv = ["minari", "--env", GRID_ENV_ID, "--policy", "expert", "--name", NAME]
    assert run_main(capsys, *argv, "--episodes", 4)[0] == 0
    rc, _, err = run_main(capsys, *argv, "--episodes", 6)
    assert rc == 2 and "already holds files" in err and "--force" in err
    assert load(NAME).total_episodes == 4
    rc, _, err = run_main(capsys, *argv, "--episodes", 6, "--force", "--author", "me", "--code-permalink", "https://x")
    assert rc == 0, err
    ds = load(NAME)
    assert ds.total_episodes == 6 and ds.storage.metadata["author"] == {"me"}
    assert ds.storage.metadata["code_permalink"] == "https://x"
    assert sorted(p.name for p in (mds / "gridnav").iterdir()) == ["GridNav-expert-v0"]
    with pytest.raises(DatasetError, match="already"):
        export(NAME, gym.make(GRID_ENV_ID), ExpertPolicy(), 1)
    with pytest.raises(ConfigError, match="a gridnav environment"):
        export("gridnav/c-v0", gym.make("CartPole-v1"), ExpertPolicy(), 1)


class _FailingExpert(ExpertPolicy):
    """The expert, failing when episode 5 starts (a defect in the middle of an export)."""

    def reset(self, worlds, diagonal, first_index=0):
        if first_index == 5:
            raise RuntimeError("policy failed")
        super().reset(worlds, diagonal, first_index)


def test_an_export_that_fails_midway_leaves_no_dataset_and_keeps_the_old_one(mds):
    with pytest.raises(RuntimeError, match="policy failed"):
        export(NAME, gym.make(GRID_ENV_ID), _FailingExpert(), 9)
    assert _files(mds) == ["gridnav"]  # no dataset, no staging folder
    export(NAME, gym.make(GRID_ENV_ID), ExpertPolicy(), 3)
    with pytest.raises(RuntimeError, match="policy failed"):
        export(NAME, gym.make(GRID_ENV_ID), _FailingExpert(), 9, replace=True)
    assert load(NAME).total_episodes == 3 and sorted(p.name for p in (mds / "gridnav").iterdir()) == [NAME[8:]]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_export_exits_130_and_leaves_no_dataset(sig, tmp_path):
    root = tmp_path / "mds"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MINARI_DATASETS_PATH": str(root)}
    p = subprocess.Popen([sys.executable, "-m", "gridnav.app.cli", "minari", "--env", GRID_ENV_ID, "--episodes",
                          "1000000", "--policy", "expert", "--name", NAME], cwd=tmp_path, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while p.poll() is None and time.monotonic() < deadline:  # until the staging folder holds episodes
        if root.joinpath("gridnav").is_dir() and any((s / "data" / "5").is_dir() for s in (root / "gridnav").iterdir()):
            break
        time.sleep(0.02)
    assert p.poll() is None, p.communicate()
    os.killpg(p.pid, sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130 and err == "gridnav: interrupted\n" and out == ""
    assert _files(root) == [] or _files(root) == ["gridnav"]
    with pytest.raises(DatasetError, match="no Minari dataset"):
        load(NAME, root)


# ----------------------------------------------------------------------------- help, example

def test_help_and_the_example(tmp_path):
    r = subprocess.run([sys.executable, "-m", "gridnav.app.cli", "minari", "--help"], capture_output=True, text=True,
                       cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert r.returncode == 0 and r.stderr == ""
    for flag in ("--env", "--walls", "--episodes", "--policy", "--name", "--out", "--seed", "--force"):
        assert flag in r.stdout
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "minari_roundtrip.py"), "--episodes", "30",
                        "--worlds", "30", "--out", str(tmp_path / "mds")], capture_output=True, text=True,
                       cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("30 episodes, ") and "rows" in lines[1] and lines[-1].startswith("closed-loop success")
    assert (tmp_path / "mds" / "gridnav" / "GridNav-expert-v0" / "data" / "metadata.json").is_file()


def test_train_never_writes_its_model_into_the_minari_dataset_it_reads(mds, capsys):
    rc = main(["minari", "--env", GRID_ENV_ID, "--episodes", "5", "--policy", "expert", "--name", NAME])
    assert rc == 0
    folder = mds / NAME
    before = _files(folder)
    for out in (folder / "m", folder, mds):  # inside it, the folder itself, a folder holding it
        rc, _, err = run_main(capsys, "train", "--data", f"minari:{NAME}", "--model", "logreg", "--out", out)
        assert rc == 2 and err.count("\n") == 1 and "an input of this command" in err, err
    assert _files(folder) == before
