"""DAgger: labels are the distance-field optimum, the dataset grows, DAgger beats behaviour
cloning, and a mixture with 0 < beta < 1 really mixes."""

import subprocess
import sys
from pathlib import Path

import numpy as np

import pytest

from gridnav import ConfigError, DatasetConfig, WorldConfig, distance_field, optimal_moves, rebuild_world
from gridnav.dagger import DaggerConfig, DatasetLearner, Mixture, dagger, full_coverage_dataset, label_rows
from gridnav.directions import closest_to_bearing
from gridnav.evaluate import EvalConfig, ExpertPolicy, eval_worlds, run_episodes
from gridnav.models import make_model
from gridnav.policy import Policy
from gridnav.sensors import goal_features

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
            assert a == closest_to_bearing(int(masks[y, x]), d)


def test_label_rows_drop_the_goal_and_unreachable_cells():
    config = DatasetConfig(runs=1, seed=2)
    w = rebuild_world(config, 0)
    cells = [w.goal, w.start]
    rows = label_rows(w, 0, cells, np.zeros((2, 8)), "free")
    assert list(zip(rows.position_x, rows.position_y)) == [w.start]


def test_label_rows_keep_the_backend_readings_unrounded():
    config = DatasetConfig(runs=1, seed=2)
    w = rebuild_world(config, 0)
    readings = np.full((1, 8), 2.4)
    rows = label_rows(w, 0, [w.start], readings, "free")
    assert rows["sensor_3"].dtype == np.float64 and rows["sensor_3"].tolist() == [2.4]
    ints = label_rows(w, 0, [w.start], np.full((1, 8), 2), "free")
    assert str(ints["sensor_3"].dtype) == "int16"


def test_dagger_dataset_grows_and_every_iteration_is_scored():
    config = DaggerConfig(train=DatasetConfig(runs=60, seed=1), iterations=2, eval_worlds=20)
    its = dagger(DatasetLearner(small_rf, "dist+dir"), config)
    assert [i.iteration for i in its] == [0, 1, 2]
    assert [i.beta for i in its] == [1.0, 0.5, 0.25]
    assert its[0].rows == 707 and its[0].rows < its[1].rows < its[2].rows
    assert [it.summary["episodes"] for it in its] == [20, 20, 20]


class SpyExecutor:
    """An executor (gridnav.parallel's protocol) that runs every job here and counts them."""

    parallelism = 2

    def __init__(self):
        self.tasks = 0

    def imap(self, fn, jobs):
        for job in jobs:
            self.tasks += 1
            yield fn(job)


def test_a_classifier_dagger_runs_its_work_on_the_executor_with_the_local_result():
    config = DaggerConfig(train=DatasetConfig(runs=60, seed=1), iterations=1, eval_worlds=20)
    spy = SpyExecutor()
    there = dagger(DatasetLearner(small_rf, "dist+dir"), config, executor=spy)
    here = dagger(DatasetLearner(small_rf, "dist+dir"), config)
    assert spy.tasks >= 4  # the dataset, then each iteration's collection and scoring, in chunks
    assert [(i.rows, i.summary) for i in there] == [(i.rows, i.summary) for i in here]


@pytest.mark.parametrize("learner", [["--model", "gru"], ["--model", "rf", "--features", "egomap"],
                                     ["--model", "rf", "--expert", "mapping"]])
def test_a_memory_dagger_refuses_ray_up_front_in_one_line(tmp_path, capsys, learner):
    from gridnav.app.cli import main

    out = tmp_path / "x"
    assert main(["dagger", *learner, "--walls", "3", "--ray", "127.0.0.1:1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gridnav: error: --ray:") and "memory learners" in err[0]
    assert not out.exists()


def test_a_learner_that_logs_episodes_refuses_an_executor_before_any_work():
    from gridnav.policies.imitation import ClassifierLearner, GRULearner

    config = DaggerConfig(train=DatasetConfig(runs=5, seed=1), iterations=1, eval_worlds=5)
    spy = SpyExecutor()
    for learner in (GRULearner(), ClassifierLearner(small_rf, "egomap"), ClassifierLearner(small_rf, "dist+dir", "mapping")):
        with pytest.raises(ConfigError, match="logs its rollouts in this process"):
            dagger(learner, config, executor=spy)
    assert spy.tasks == 0


# DAgger against behaviour cloning, fixed setting: a 10-tree forest, 60 training runs, three
# iterations (beta 0.5, 0.25, 0.125), 300 evaluation worlds, seed 0. Measured: behaviour cloning
# (iteration 0, 699 rows) succeeds in 0.630 of the worlds, DAgger's iteration 3 (2844 rows) in
# 0.753. The test asks for at least 8 points (about three standard errors of either rate).
DAGGER_MARGIN = 0.08


def test_dagger_beats_behaviour_cloning_by_a_margin():
    config = DaggerConfig(train=DatasetConfig(runs=60, seed=0), iterations=3, beta=0.5, eval_worlds=300, seed=0)
    its = dagger(DatasetLearner(small_rf, "dist+dir"), config)
    bc, last = its[0].summary["success_rate"], its[-1].summary["success_rate"]
    assert last >= bc + DAGGER_MARGIN, (bc, last)


def test_dagger_refuses_two_label_rules():
    with pytest.raises(ConfigError, match="train.world.diagonal"):
        DaggerConfig(train=DatasetConfig(runs=5, world=WorldConfig(diagonal="free")), eval=EvalConfig(backend="physics"))
    with pytest.raises(ConfigError, match="train.world.diagonal"):
        DaggerConfig(train=DatasetConfig(runs=5), eval=EvalConfig(diagonal="no-corner-cut"))
    ok = DaggerConfig(train=DatasetConfig(runs=5, world=WorldConfig(diagonal="no-corner-cut")),
                      eval=EvalConfig(backend="physics"))
    assert ok.rule == "no-corner-cut"


class _Contrary(Policy):
    """A learner that never agrees with the expert: the expert's move turned by 45 degrees."""

    name = "contrary"

    def __init__(self):
        self.expert = ExpertPolicy()

    def reset(self, worlds, diagonal, first_index=0):
        self.expert.reset(worlds, diagonal)

    def act(self, obs, episodes):
        return (self.expert.act(obs, episodes) + 1) % 8


@pytest.mark.parametrize("beta", [0.3, 0.7])
def test_a_mixture_strictly_between_0_and_1_mixes_at_its_beta(beta):
    worlds = eval_worlds(WorldConfig(), 200, seed=4)
    config = EvalConfig(on_collision="stay", loop_window=0)
    eps = run_episodes(Mixture(ExpertPolicy(), _Contrary(), beta, seed=9), worlds, config)
    expert = ExpertPolicy()
    expert.reset(worlds, "free")
    total = from_expert = 0
    for i, e in enumerate(eps):
        cells = np.array(e.cells[:-1])
        _, bearing = goal_features(cells[:, 0], cells[:, 1], *e.world.goal)
        want = expert.act({"cell_x": cells[:, 0], "cell_y": cells[:, 1], "goal_direction": bearing},
                          np.full(len(cells), i))
        from_expert += int(np.sum(np.array(e.actions) == want))
        total += len(cells)
    share = from_expert / total
    assert total > 2500
    assert abs(share - beta) < 0.03, (share, total)  # ~3.5 binomial standard errors
    again = run_episodes(Mixture(ExpertPolicy(), _Contrary(), beta, seed=9), worlds, config)
    assert [e.actions for e in again] == [e.actions for e in eps]  # deterministic
    other = run_episodes(Mixture(ExpertPolicy(), _Contrary(), beta, seed=10), worlds, config)
    assert [e.actions for e in other] != [e.actions for e in eps]  # the coin flips come from the seed


def test_cli_dagger_writes_models_metrics_and_plot(tmp_path):
    out = tmp_path / "dag"
    r = subprocess.run([sys.executable, "-m", "gridnav.app.cli", "dagger", "--model", "nb", "--iterations", "1",
                        "--runs", "40", "--eval-worlds", "10", "--full-coverage", "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    names = {p.name for p in out.iterdir()}
    assert {"iteration_0", "iteration_1", "full_coverage", "metrics.json", "report.md", "success.png"} <= names
    assert (out / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _dagger_cli(capsys, out, model, iterations, *extra):
    from gridnav.app.cli import main

    rc = main(["dagger", "--model", model, "--iterations", str(iterations), "--runs", "20", "--eval-worlds", "5",
               "--out", str(out), *extra])
    return rc, capsys.readouterr().err


def test_dagger_owns_its_out_folder_and_replaces_it_whole_only_when_forced(tmp_path, capsys):
    """A second run on the first's --out is refused in one line (it would have mixed the two:
    the first run's iteration_1 left beside the second's metrics); --force replaces the folder
    whole, so only the second run's files remain; a model folder as --out is refused too."""
    import json

    from gridnav.models import make_model, save_model

    out = tmp_path / "d"
    assert _dagger_cli(capsys, out, "rf", 1)[0] == 0
    before = sorted(p.name for p in out.iterdir())
    assert "iteration_1" in before
    rc, err = _dagger_cli(capsys, out, "nb", 0)
    assert rc == 2 and err.count("\n") == 1 and "already holds files" in err and "--force" in err
    assert sorted(p.name for p in out.iterdir()) == before
    assert _dagger_cli(capsys, out, "nb", 0, "--force")[0] == 0
    assert sorted(p.name for p in out.iterdir()) == ["iteration_0", "metrics.json", "report.md", "success.png"]
    assert json.loads((out / "metrics.json").read_text())["model"] == "nb"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]  # no staging or old folder left
    model = tmp_path / "model"
    save_model(make_model("nb").fit(np.zeros((4, 10)), np.arange(4) % 2), model, "dist+dir")
    rc, err = _dagger_cli(capsys, model, "nb", 0)
    assert rc == 2 and "already holds files" in err


def test_an_interrupted_dagger_leaves_nothing_at_its_out(tmp_path):
    """SIGTERM after the first iteration is saved: exit 130, and no folder (nor staging) that
    `evaluate --policy` could take for a result."""
    import signal

    out = tmp_path / "d"
    p = subprocess.Popen([sys.executable, "-m", "gridnav.app.cli", "dagger", "--model", "nb", "--iterations", "50",
                          "--runs", "30", "--eval-worlds", "5", "--out", str(out)], cwd=ROOT, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    for line in p.stdout:
        if line.startswith("iteration 1 "):
            break
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert list(tmp_path.iterdir()) == []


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
