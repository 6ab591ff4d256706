"""DAgger: labels are the distance-field optimum, the dataset grows, learners are scored."""

import subprocess
import sys
from pathlib import Path

import numpy as np

from gridnav import DatasetConfig, WorldConfig, distance_field, optimal_moves, rebuild_world
from gridnav.dagger import DaggerConfig, MixturePolicy, dagger, full_coverage_dataset, label_rows
from gridnav.evaluate import EvalConfig, ExpertPolicy, pick_optimal
from gridnav.models import make_model

ROOT = Path(__file__).resolve().parents[1]


def small_rf():
    return make_model("rf", random_state=0, n_estimators=10, n_jobs=1)


def test_labels_are_the_distance_field_optimum():
    config = DatasetConfig(runs=30, seed=5)
    df = full_coverage_dataset(config)
    for r in range(config.runs):
        w = rebuild_world(config, r)
        dist = distance_field(w.occupancy, w.goal)
        masks = optimal_moves(w.occupancy, w.goal)
        rows = df[df.run_id == r]
        reachable = np.isfinite(dist) & ~w.occupancy
        reachable[w.goal[1], w.goal[0]] = False
        assert len(rows) == reachable.sum()  # every free cell that can reach the goal, once
        xs, ys = rows.position_x.to_numpy(), rows.position_y.to_numpy()
        assert np.array_equal(rows.optimal_actions.to_numpy(), masks[ys, xs])
        for x, y, a, d in zip(xs, ys, rows.action, rows.goal_direction):
            nx, ny = x + [0, 1, 1, 1, 0, -1, -1, -1][a], y + [1, 1, 0, -1, -1, -1, 0, 1][a]
            step = 2 ** 0.5 if a % 2 else 1.0
            assert abs(dist[ny, nx] + step - dist[y, x]) < 1e-9  # the label is an optimal move
            assert a == pick_optimal(int(masks[y, x]), d)


def test_label_rows_drop_the_goal_and_unreachable_cells():
    config = DatasetConfig(runs=1, seed=2)
    w = rebuild_world(config, 0)
    cells = [w.goal, w.start]
    rows = label_rows(w, 0, cells, np.zeros((2, 8)), "free")
    assert list(zip(rows.position_x, rows.position_y)) == [w.start]


def test_dagger_dataset_grows_and_every_iteration_is_scored():
    config = DaggerConfig(train=DatasetConfig(runs=60, seed=1), iterations=2, eval_worlds=20)
    its = dagger(small_rf, "dist+dir", config)
    assert [i.iteration for i in its] == [0, 1, 2]
    assert [i.beta for i in its] == [0.0, 0.5, 0.25]
    assert its[0].rows < its[1].rows < its[2].rows
    for it in its:
        assert it.summary["episodes"] == 20 and 0.0 <= it.summary["success_rate"] <= 1.0


def test_mixture_of_pure_expert_is_the_expert():
    from gridnav.evaluate import eval_worlds, run_episodes

    worlds = eval_worlds(WorldConfig(), 10, seed=3)

    class Never:
        name = "never"

        def reset(self, worlds, diagonal):
            pass

        def act(self, obs, episodes):
            return np.zeros(len(episodes), dtype=np.int64)

    a = run_episodes(MixturePolicy(Never(), 1.0, 0), worlds, EvalConfig())
    b = run_episodes(ExpertPolicy(), worlds, EvalConfig())
    assert [e.actions for e in a] == [e.actions for e in b]


def test_cli_dagger_writes_models_metrics_and_plot(tmp_path):
    out = tmp_path / "dag"
    r = subprocess.run([sys.executable, "-m", "gridnav.app.cli", "dagger", "--model", "nb", "--iterations", "1",
                        "--runs", "40", "--eval-worlds", "10", "--full-coverage", "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    names = {p.name for p in out.iterdir()}
    assert {"iteration_0", "iteration_1", "full_coverage", "metrics.json", "report.md", "success.png"} <= names
    assert (out / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_closed_loop_example_runs():
    r = subprocess.run([sys.executable, "examples/closed_loop.py", "--preset", "paper-3k", "--runs", "60",
                        "--worlds", "10", "--physics-worlds", "5", "--models", "nb,rf"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "| rf |" in r.stdout and "physics" in r.stdout


def test_quickstart_example_runs():
    r = subprocess.run([sys.executable, "examples/quickstart.py", "50"], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "50 runs ->" in r.stdout
