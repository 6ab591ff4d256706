"""The GRU memory policy: sequence handling (a padded batch, one sequence at a time and lockstep
stepping give the same moves), truncated BPTT still carries memory across chunks, safe files,
lockstep evaluation with one hidden state per episode, and memory DAgger from the CLI."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from gridnav.errors import ModelFileError  # noqa: E402
from gridnav.evaluate import EvalConfig, eval_worlds, run_episodes  # noqa: E402
from gridnav.models.gru import (STEP_FEATURES, GRUConfig, GRUPolicy, fit_gru, is_gru_folder, load_gru,  # noqa: E402
                                save_gru)
from gridnav.world import WorldConfig  # noqa: E402


def random_sequences(n, seed, lo=3, hi=30):
    rng = np.random.default_rng(seed)
    seqs = [rng.normal(size=(int(rng.integers(lo, hi)), len(STEP_FEATURES))).astype(np.float32) for _ in range(n)]
    return seqs, [rng.integers(0, 8, len(s)) for s in seqs]


@pytest.fixture(scope="module")
def model():
    seqs, labels = random_sequences(40, 1)
    return fit_gru(seqs, labels, GRUConfig(hidden=16, embed=8, epochs=2, batch=8, tbptt=5))


def test_padded_batch_equals_one_sequence_at_a_time_and_stepping(model):
    seqs, _ = random_sequences(7, 2)
    batch = model.logits(seqs)  # one padded batch of 7 lengths
    for s, b in zip(seqs, batch):
        alone = model.logits([s])[0]
        assert alone.shape == (len(s), 8)
        np.testing.assert_allclose(b, alone, atol=1e-5)
        assert np.array_equal(b.argmax(1), alone.argmax(1))
        h = np.zeros((1, model.config.hidden), dtype=np.float32)
        steps = []
        for t in range(len(s)):
            out, h = model.step(s[t:t + 1], h)
            steps.append(out[0])
        np.testing.assert_allclose(np.array(steps), alone, atol=1e-5)


def test_truncated_bptt_keeps_memory_across_chunks():
    """Label at every step = which of two input patterns came at step 0; later inputs are noise.
    With 4-step chunks over 16 steps the state must carry it over three chunk boundaries."""
    rng = np.random.default_rng(4)
    seqs, labels = [], []
    for _ in range(200):
        x = rng.normal(0, 1, size=(16, len(STEP_FEATURES))).astype(np.float32)
        c = int(rng.integers(2))
        x[0] = 0.0
        x[0, c] = 5.0
        seqs.append(x)
        labels.append(np.full(16, 3 + c))
    m = fit_gru(seqs, labels, GRUConfig(hidden=32, embed=16, epochs=30, batch=20, tbptt=4, lr=1e-2))
    test, truth = [], []
    for _ in range(50):
        x = rng.normal(0, 1, size=(16, len(STEP_FEATURES))).astype(np.float32)
        c = int(rng.integers(2))
        x[0] = 0.0
        x[0, c] = 5.0
        test.append(x)
        truth.append(3 + c)
    late = np.array([lg[12:].argmax(1) for lg in m.logits(test)])  # the last chunk
    assert (late == np.array(truth)[:, None]).mean() >= 0.9


def test_save_load_round_trip_and_tampering(model, tmp_path):
    save_gru(model, tmp_path / "g", {"note": "test"})
    assert is_gru_folder(tmp_path / "g") and not is_gru_folder(tmp_path)
    back = load_gru(tmp_path / "g")
    seqs, _ = random_sequences(3, 5)
    for a, b in zip(model.logits(seqs), back.logits(seqs)):
        np.testing.assert_array_equal(a, b)
    manifest = json.loads((tmp_path / "g" / "manifest.json").read_text())
    assert manifest["format"] == "gridnav-gru" and manifest["train_config"] == {"note": "test"}
    w = tmp_path / "g" / "gru.safetensors"
    data = bytearray(w.read_bytes())
    data[-1] ^= 1
    w.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="sha256"):
        load_gru(tmp_path / "g")


def test_policy_lockstep_equals_one_episode_at_a_time(model):
    worlds = eval_worlds(WorldConfig(wall_count=3), 12, 6)
    a = run_episodes(GRUPolicy(model), worlds, EvalConfig(), lockstep=True)
    b = run_episodes(GRUPolicy(model), worlds, EvalConfig(), lockstep=False)
    assert [e.actions for e in a] == [e.actions for e in b]
    assert len({len(e.actions) for e in a}) > 1  # episodes of different lengths ran side by side


def test_masked_policy_never_drives_into_a_cell_its_rays_show_blocked(model):
    worlds = eval_worlds(WorldConfig(wall_count=3, obstacle_prob=0.3), 30, 7)
    eps = run_episodes(GRUPolicy(model), worlds, EvalConfig(on_collision="stay", loop_window=0))
    for e in eps:
        for sensors, a in zip(e.sensors, e.actions):
            assert sensors[a] >= 1 or not (np.asarray(sensors) >= 1).any()


def test_masked_policy_never_cuts_a_corner_under_no_corner_cut(model):
    worlds = eval_worlds(WorldConfig(wall_count=3, obstacle_prob=0.3, diagonal="no-corner-cut"), 30, 8)
    eps = run_episodes(GRUPolicy(model), worlds, EvalConfig(diagonal="no-corner-cut", on_collision="stay", loop_window=0))
    assert not any("collision" in e.statuses for e in eps)


def cup(rng, size=14):
    """A U-shaped cup open to the south, the start inside it, the goal north of its top wall."""
    from gridnav.world import GridWorld

    occ = np.zeros((size, size), bool)
    length, depth = int(rng.integers(5, 10)), int(rng.integers(3, 6))
    x0, top = int(rng.integers(1, size - length - 1)), int(rng.integers(depth + 1, size - 3))
    occ[top, x0:x0 + length] = True
    occ[top - depth:top, x0] = occ[top - depth:top, x0 + length - 1] = True
    start = (int(rng.integers(x0 + 1, x0 + length - 1)), int(rng.integers(top - depth, top)))
    goal = (int(rng.integers(max(0, x0 - 1), min(size, x0 + length + 1))), int(rng.integers(top + 1, size)))
    return GridWorld(occ, start, goal)


def test_gru_escapes_cups_that_a_memoryless_forest_cannot():
    """Fixed small setting: 100 training and 100 fresh cup worlds, BC + 4 DAgger iterations on the
    mapping expert's labels for both learners. Measured: GRU 0.96, Random Forest (dist+dir) 0.61;
    the test asks for a margin of 0.25."""
    from gridnav.dagger import DaggerConfig
    from gridnav.dataset import DatasetConfig
    from gridnav.models import make_model
    from gridnav.dagger import dagger
    from gridnav.policies.imitation import ClassifierLearner, GRULearner

    rng = np.random.default_rng(0)
    train = [cup(rng) for _ in range(100)]
    test = [cup(np.random.default_rng([1, i])) for i in range(100)]
    cfg = DaggerConfig(train=DatasetConfig(runs=1), iterations=4, eval_worlds=1, seed=0)
    rf = dagger(ClassifierLearner(lambda: make_model("rf", random_state=0, n_estimators=20), "dist+dir", "mapping"),
                cfg, worlds=train, eval_on=test)[-1].summary["success_rate"]
    gru = dagger(GRULearner(GRUConfig(epochs=10, hidden=64), refit_epochs=4, expert="mapping"), cfg,
                 worlds=train, eval_on=test)[-1].summary["success_rate"]
    assert gru >= rf + 0.25, (gru, rf)


def test_cli_dagger_gru_and_evaluate_its_folder(tmp_path):
    from gridnav.app.cli import main

    out = tmp_path / "d"
    assert main(["dagger", "--model", "gru", "--expert", "mapping", "--runs", "20", "--iterations", "1", "--walls", "3",
                 "--eval-worlds", "10", "--epochs", "1", "--refit-epochs", "1", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert [r["iteration"] for r in m["iterations"]] == [0, 1] and m["expert"] == "mapping"
    assert m["iterations"][1]["rows"] > m["iterations"][0]["rows"]
    assert is_gru_folder(out / "iteration_1")
    j = tmp_path / "e.json"
    assert main(["evaluate", "--policy", str(out), "--worlds", "5", "--json", str(j)]) == 0
    assert json.loads(j.read_text())["episodes"] == 5


def test_cli_refuses_an_unknown_expert(tmp_path, capsys):
    from gridnav.app.cli import main

    assert main(["dagger", "--model", "gru", "--expert", "oracle", "--out", str(tmp_path / "x")]) == 2
    assert "expert" in capsys.readouterr().err
