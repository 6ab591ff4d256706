"""Richer sensors: 16 and 32 rays (gridnav.sensors) through datasets, models, evaluation, physics
and the Gymnasium environments; and the 8 rays unchanged, bit for bit.

The reference for the non-lattice rays is written plainly here: every crossing of the ray with
a grid line, sorted, cuts the ray into pieces that each lie in one cell (the piece's midpoint
names it); the first piece in a blocked cell or outside the grid ends the ray. Nothing of the
traversal under test (its stepping order, its expression for the distance) is reused.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import physics
from gridnav import ConfigError, GridWorld, WorldConfig, generate_world, grid_sensors
from gridnav.dataset import DatasetConfig, column_rules, generate_dataset, load_dataset, save_dataset
from gridnav.errors import DatasetError, FeatureSetMismatchError
from gridnav.evaluate import EvalConfig, ExpertPolicy, ModelPolicy, RandomPolicy, evaluate, run_episodes
from gridnav.features import feature_columns, feature_matrix
from gridnav.sensors import RAYS, lattice_readings, ray_angles, ray_vectors, step_lengths
from gridnav_reference import ray_walk
from worlds import free_cells, random_world

ROOT = Path(__file__).resolve().parents[1]


def reference_reading(occ, x, y, angle) -> float:
    """d / L - 1/2 of a non-lattice ray from the centre of (x, y), by cutting it at every grid line."""
    h, w = occ.shape
    s, c = math.sin(angle), math.cos(angle)
    ox, oy = x + 0.5, y + 0.5
    cuts = sorted([(k - ox) / s for k in range(w + 1) if (k - ox) / s > 0]
                  + [(k - oy) / c for k in range(h + 1) if (k - oy) / c > 0])
    m = max(abs(s), abs(c))
    prev = 0.0
    for t in cuts + [cuts[-1] + 1.0]:
        mid = (prev + t) / 2
        cx, cy = math.floor(ox + s * mid), math.floor(oy + c * mid)
        if not (0 <= cx < w and 0 <= cy < h) or occ[cy][cx]:
            return prev * m - 0.5
        prev = t
    raise AssertionError("the ray never left the grid")


# ----------------------------------------------------------------------------- the definition

def test_angles_vectors_and_the_lattice():
    for n in RAYS:
        a = ray_angles(n)
        assert a.shape == (n,) and a[1] == pytest.approx(2 * math.pi / n)
        v = ray_vectors(n)
        assert np.array_equal(np.abs(v).max(axis=1), np.ones(n))  # a step crosses one column or row
        assert np.allclose(np.arctan2(v[:, 0], v[:, 1]) % (2 * math.pi), a)
        assert np.allclose(step_lengths(n), 1 / np.maximum(np.abs(np.sin(a)), np.abs(np.cos(a))))
    assert ray_vectors(16)[::2].tolist() == ray_vectors(8).tolist() == ray_vectors(32)[::4].tolist()
    assert ray_vectors(8).tolist() == [[0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1]]
    for bad in (12, 0, 8.0, True, "16"):
        with pytest.raises(ConfigError, match="rays"):
            ray_angles(bad)


def test_hand_worked_readings():
    w = GridWorld.from_ascii("""
.....
.....
..#..
.S...
....G
""")
    r = grid_sensors(w.occupancy, [(1, 1)], 16)[0]
    # ray 1 (22.5 degrees, step (tan 22.5, 1)): crosses y = 2 after 0.5 steps into (1, 2), free,
    # then x = 2 after 0.5 / tan 22.5 = 1.207 steps into (2, 2), blocked: reads 1.207 - 0.5
    assert r[1] == pytest.approx(0.5 * (1 + math.sqrt(2)) - 0.5, abs=1e-12)
    assert r[3] == pytest.approx(r[1], abs=1e-12)  # 67.5 degrees: the mirror image, into (2, 2) too
    # ray 5 (112.5 degrees, step (1, -tan 22.5)): (2, 1) (2, 0) (3, 0) (4, 0), then the east edge
    # after 3.5 steps (the south edge would be after 2.5 / tan 22.5 = 6.04): reads 3
    assert r[5] == pytest.approx(3.0, abs=1e-12)
    assert [r[0], r[2], r[4], r[8]] == [3.0, 0.0, 3.0, 1.0]  # the lattice rays N, NE, E, S: counts


@pytest.mark.parametrize("n", [16, 32])
def test_traversal_matches_the_plain_reference_on_random_worlds(n):
    rng = np.random.default_rng(1400 + n)
    angles = ray_angles(n)
    off = [j for j in range(n) if j % (n // 8)]
    checked = 0
    for _ in range(200):
        w = random_world(rng, hi=14)
        occ = w.occupancy
        cells = free_cells(w)
        cells = cells[rng.choice(len(cells), size=min(len(cells), 6), replace=False)]
        got = grid_sensors(occ, cells, n)
        assert got.dtype == np.float64 and got.shape == (len(cells), n)
        for k, (x, y) in enumerate(cells):
            want = [reference_reading(occ, int(x), int(y), angles[j]) for j in off]
            assert np.allclose(got[k, off], want, rtol=0, atol=1e-9), (occ.astype(int), x, y)
            assert got[k, :: n // 8].tolist() == ray_walk(occ, int(x), int(y))  # the lattice rays: counts
            checked += len(off)
    assert checked > 200 * 3 * len(off)


def test_lattice_subset_is_the_eight_ray_sensor():
    rng = np.random.default_rng(7)
    for _ in range(60):
        w = random_world(rng, hi=14)
        cells = free_cells(w)
        eight = grid_sensors(w.occupancy, cells)
        assert eight.dtype == np.int64
        assert np.array_equal(grid_sensors(w.occupancy, cells, 16)[:, ::2], eight)
        assert np.array_equal(grid_sensors(w.occupancy, cells, 32)[:, ::4], eight)
        obs = {f"sensor_{j}": v for j, v in enumerate(grid_sensors(w.occupancy, cells, 32).T)}
        assert np.array_equal(lattice_readings(obs), eight)


# ----------------------------------------------------------------------------- 8 rays unchanged

def _eight_ray_figures() -> dict:
    """Figures of every 8-ray path; EIGHT_RAY_FIGURES holds them as computed by the code before
    rays became a parameter (main at c868aa7, running this function's body there). The dataset
    figure leaves out ``goal_direction``, which changed on purpose with the portable bearing
    (issue 20; tests/test_portable.py checks it against an independent recomputation); the
    environments' figure was split then into the grid's (exact) and the physics' (4 decimals),
    both from the same observations as before."""
    def h(a):
        return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]

    out = {}
    df = generate_dataset(DatasetConfig(runs=200, world=WorldConfig(wall_count=3), expert="paper"))
    out["dataset"] = h(np.concatenate([df[c].to_numpy().astype(np.float64) for c in df.columns if c != "goal_direction"]))
    out["meta"] = json.dumps(df.attrs["gridnav"]["config"], sort_keys=True)
    g, p = [], []
    for s in range(20):
        w = generate_world(WorldConfig(wall_count=3), np.random.default_rng(s))
        cells = free_cells(w)
        g.append(grid_sensors(w.occupancy, cells))
        p.append(physics.PhysicsWorld(w).read_sensors(cells + 0.5))
    out["grid"] = h(np.concatenate(g))
    out["physics"] = h(np.concatenate(p))
    # loop_window=0: the random policy is not under the loop rule any more (it was at c868aa7)
    s, _ = evaluate(RandomPolicy(3), WorldConfig(wall_count=3), 40, 0, EvalConfig(on_collision="stay", loop_window=0))
    out["eval_grid"] = [s["success_rate"], s["spl"], s["collision_rate"]]
    s, _ = evaluate(ExpertPolicy(), WorldConfig(wall_count=3, diagonal="no-corner-cut"), 8, 0, EvalConfig(backend="physics"))
    out["eval_physics"] = [s["success_rate"], s["spl"]]
    obs = {}
    for env_id in ("gridnav/GridNav-v0", "gridnav/PhysicsNav-v0"):
        e = gym.make(env_id, walls=3)
        o, _ = e.reset(seed=5)
        obs[env_id] = [o]
        for a in [2, 1, 0, 3, 2, 2]:
            o, *_ = e.step(a)
            obs[env_id].append(o)
    out["envs"] = h(np.concatenate(obs["gridnav/GridNav-v0"]))
    # physics observations come from pymunk positions (floats of a C library whose last bits a
    # compiler may change): pinned to 4 decimals
    out["envs_physics"] = h(np.round(np.concatenate(obs["gridnav/PhysicsNav-v0"]).astype(np.float64), 4) + 0.0)
    return out


EIGHT_RAY_FIGURES = {
    "dataset": "b4b24551f2ee33cb",
    "meta": '{"expert": "paper", "runs": 200, "seed": 0, "workers": 1, "world": {"diagonal": "free", '
            '"max_attempts": 100, "min_start_goal_distance": 8.0, "obstacle_prob": 0.1, "size": 20, '
            '"wall_count": 3, "wall_max_len": 10, "wall_min_len": 3}}',
    "grid": "65c72a53b3da5cae", "physics": "32879976cdbe62b5", "eval_grid": [0.0, 0.0, 1.0],
    "eval_physics": [1.0, 1.0], "envs": "66274e4d3e5bc9a8", "envs_physics": "a045682fe475f677",
}


@pytest.mark.golden
def test_eight_rays_are_bit_identical_to_the_code_before_rays():
    assert _eight_ray_figures() == EIGHT_RAY_FIGURES


# ----------------------------------------------------------------------------- physics

@pytest.mark.parametrize("n", [16, 32])
def test_physics_equals_grid_at_cell_centres(n):
    """Off the lattice no ray from a centre passes a corner, so nothing grazes: physics == grid
    exactly. The lattice rays read what the 8-ray physics sensor reads (its corner rule)."""
    rng = np.random.default_rng(90 + n)
    off = np.array([j % (n // 8) != 0 for j in range(n)])
    total = 0
    for _ in range(40):
        w = random_world(rng, hi=14)
        cells = free_cells(w)
        r = physics.PhysicsWorld(w, rays=n).read_sensors(cells + 0.5)
        g = grid_sensors(w.occupancy, cells, n)
        assert np.array_equal(r[:, off], g[:, off])
        assert np.array_equal(r[:, ~off], physics.PhysicsWorld(w).read_sensors(cells + 0.5))
        rays = physics.PhysicsWorld(w, rays=n).sensor_rays(cells + 0.5, exact=True)
        assert np.array_equal(rays.readings, r) and np.array_equal(rays.exact, r)
        ends = (cells + 0.5)[:, None, :] + (r + 0.5)[:, :, None] * ray_vectors(n)[None]
        assert np.allclose(rays.hit_points, ends, atol=1e-9)
        total += int(off.sum()) * len(cells)
    assert total > 40 * 10 * (n - 8)


# ----------------------------------------------------------------------------- datasets

def test_dataset_round_trip_with_16_rays(tmp_path):
    config = DatasetConfig(runs=40, world=WorldConfig(wall_count=2), rays=16)
    df = generate_dataset(config)
    assert [c for c in df.columns if c.startswith("sensor_")] == [f"sensor_{j}" for j in range(16)]
    assert all(str(df[f"sensor_{j}"].dtype) == "float64" for j in range(16))
    assert df.attrs["gridnav"]["config"]["rays"] == 16
    assert np.any(df["sensor_1"] != np.floor(df["sensor_1"]))  # non-lattice rays read fractions
    eight = generate_dataset(DatasetConfig(runs=40, world=WorldConfig(wall_count=2)))
    assert "rays" not in eight.attrs["gridnav"]["config"]
    assert np.array_equal(df[[f"sensor_{2 * i}" for i in range(8)]].to_numpy(), eight[[f"sensor_{i}" for i in range(8)]])
    assert df.drop(columns=[f"sensor_{j}" for j in range(16)]).equals(eight.drop(columns=[f"sensor_{i}" for i in range(8)]))
    for name in ("d.parquet", "d.csv"):
        back = load_dataset(save_dataset(df, tmp_path / name))
        assert list(back.columns) == list(df.columns)
        assert back.dtypes.equals(df.dtypes)
        assert np.array_equal(back.to_numpy(), df.to_numpy())
    assert load_dataset(tmp_path / "d.parquet").attrs["gridnav"]["config"]["rays"] == 16
    assert column_rules(16)["sensor_15"].dtype == "float64"
    bad = df.copy()
    bad.loc[3, "sensor_5"] = 30.0  # beyond the edge along ray 5 from that row's cell
    save_dataset(bad, tmp_path / "bad.csv")
    with pytest.raises(DatasetError, match="sensor_5"):
        load_dataset(tmp_path / "bad.csv")
    with pytest.raises(ConfigError, match="rays"):
        DatasetConfig(runs=1, rays=12)


def test_cli_generate_info_and_bad_rays(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = [sys.executable, "-m", "gridnav.app.cli"]
    r = subprocess.run(run + ["generate", "--runs", "20", "--rays", "32", "--out", str(tmp_path / "d.parquet")],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(run + ["info", str(tmp_path / "d.parquet")], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0 and "rays 32" in r.stdout
    r = subprocess.run(run + ["generate", "--runs", "20", "--rays", "12", "--out", str(tmp_path / "x.parquet")],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "8, 16, 32" in r.stderr
    assert not (tmp_path / "x.parquet").exists()


# ----------------------------------------------------------------------------- models and evaluation

def test_evaluate_a_16_ray_random_forest(tmp_path, capsys):
    from sklearn.ensemble import RandomForestClassifier

    from gridnav.app.cli import main
    from gridnav.models import load_model, save_model

    df = generate_dataset(DatasetConfig(runs=150, world=WorldConfig(wall_count=3), rays=16))
    X = feature_matrix(df, "dist+dir")
    assert X.shape[1] == 18
    rf = RandomForestClassifier(n_estimators=20, random_state=0).fit(X, df["action"].to_numpy())
    save_model(rf, tmp_path / "rf16", "dist+dir")
    model = load_model(tmp_path / "rf16")
    assert model.rays == 16 and model.feature_names == feature_columns("dist+dir", 16)
    manifest = json.loads((tmp_path / "rf16" / "manifest.json").read_text())
    assert manifest["feature_names"][:16] == [f"sensor_{j}" for j in range(16)] and manifest["n_features"] == 18

    worlds = [generate_world(WorldConfig(wall_count=3), np.random.default_rng(s)) for s in range(12)]
    eps = run_episodes(ModelPolicy(model), worlds, EvalConfig(rays=16))
    assert all(len(s) == 16 for e in eps for s in e.sensors)
    assert sum(e.success for e in eps) >= 6
    with pytest.raises(FeatureSetMismatchError, match="16"):
        run_episodes(ModelPolicy(model), worlds[:2], EvalConfig())  # an 8-ray backend

    assert main(["evaluate", "--policy", str(tmp_path / "rf16"), "--worlds", "30", "--walls", "3",
                 "--json", str(tmp_path / "m.json")]) == 0
    assert json.loads((tmp_path / "m.json").read_text())["success_rate"] > 0.5
    capsys.readouterr()
    assert main(["evaluate", "--policy", str(tmp_path / "rf16"), "--worlds", "5", "--rays", "8"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "16 rays" in err[0]
    assert main(["evaluate", "--policy", "expert", "--worlds", "5", "--rays", "12"]) == 2


def test_classical_policies_read_the_lattice_rays():
    from gridnav.policies import Bug2Policy, MappingPolicy

    world = WorldConfig(wall_count=3)
    for policy in (MappingPolicy(), Bug2Policy()):
        a, _ = evaluate(policy, world, 25, 0, EvalConfig())
        b, _ = evaluate(policy, world, 25, 0, EvalConfig(rays=32))
        assert a == b


# ----------------------------------------------------------------------------- environments

@pytest.mark.parametrize("env_id", ["gridnav/GridNav-v0", "gridnav/PhysicsNav-v0"])
def test_envs_with_16_rays(env_id):
    env = gym.make(env_id, rays=16, walls=3)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.shape == (18,) and obs.shape == (18,)
    if env_id == "gridnav/GridNav-v0":
        u = env.unwrapped
        cells = np.array([u.cell])
        assert np.array_equal(obs[:16], grid_sensors(u.world.occupancy, cells, 16)[0].astype(np.float32))
        vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", rays=16, walls=3)
        vobs, _ = vec.reset(seed=[3, 4])
        assert np.array_equal(vobs[0], obs)
    with pytest.raises(ConfigError, match="rays"):
        gym.make(env_id, rays=12)


def test_rays_example_runs_headless():
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "rays.py"), "--runs", "30", "--worlds", "10"],
                       capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[1].startswith("16 rays") and "22.5:" in lines[1]
    table = [ln.split() for ln in lines[lines.index(next(ln for ln in lines if ln.startswith("rays"))) + 1:]]
    assert [row[0] for row in table] == ["8", "16", "32"]
    assert all(0.0 <= float(row[1]) <= 1.0 and len(row) == 7 for row in table)


def test_dagger_aggregates_16_ray_rows():
    from gridnav.dagger import DaggerConfig, DatasetLearner, dagger
    from gridnav.models import make_model

    config = DaggerConfig(train=DatasetConfig(runs=25, world=WorldConfig(wall_count=2), rays=16), iterations=1,
                          eval_worlds=10, seed=1)
    its = dagger(DatasetLearner(lambda: make_model("rf", n_estimators=10), "dist+dir"), config)
    assert its[-1].rows > its[0].rows
    assert [m.n_features_in_ for m in (its[0].model, its[-1].model)] == [18, 18]
