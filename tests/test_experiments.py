"""gridnav.experiments (training, and the reproduction: paper, jobs, table3, table4, report): splits,
scores, training runs, the paper's numbers against its text, the Table 3/4 pipeline on shrunken
datasets, the CLI's train / score / reproduce, and the example script."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gridnav import DatasetConfig, generate_dataset, save_dataset
from gridnav.app.cli import main
from gridnav.errors import ConfigError, DatasetError
from gridnav.experiments.training import (TrainConfig, goal_closest_labels, optimal_hits, score_predictions, split_indices,
                                 train_and_score)
from gridnav.models import load_model

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def df():
    return generate_dataset(DatasetConfig(runs=200, seed=11))


@pytest.fixture(scope="module")
def data_file(df, tmp_path_factory):
    return save_dataset(df, tmp_path_factory.mktemp("data") / "d.parquet")


def _files(root: Path):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


# ----------------------------------------------------------------------------- splits

@pytest.mark.parametrize("seed", [0, 1, 42])
def test_world_split_never_puts_a_run_on_both_sides(df, seed):
    tr, te = split_indices(df, "world", 0.2, seed)
    runs = df["run_id"].to_numpy()
    assert not set(runs[tr]) & set(runs[te])
    assert np.array_equal(np.sort(np.concatenate([tr, te])), np.arange(len(df)))
    assert len(set(runs[te])) == round(0.2 * df["run_id"].nunique())
    tr2, te2 = split_indices(df, "world", 0.2, seed)
    assert np.array_equal(te, te2) and np.array_equal(tr, tr2)


def test_world_split_depends_on_the_seed(df):
    assert not np.array_equal(split_indices(df, "world", 0.2, 0)[1], split_indices(df, "world", 0.2, 1)[1])


def test_row_split_is_the_papers_and_leaks_worlds(df):
    from sklearn.model_selection import train_test_split

    tr, te = split_indices(df, "row", 0.2, 42)
    want_tr, want_te = train_test_split(np.arange(len(df)), test_size=0.2, random_state=42)
    assert np.array_equal(tr, want_tr) and np.array_equal(te, want_te)
    runs = df["run_id"].to_numpy()
    assert len(set(runs[tr]) & set(runs[te])) > 0.5 * df["run_id"].nunique()  # the leak the world split removes


def test_stratified_row_split_keeps_the_action_shares(df):
    tr, te = split_indices(df, "row", 0.2, 3, stratify=True)
    y = df["action"].to_numpy()
    share = np.bincount(y, minlength=8) / len(y)
    assert np.abs(np.bincount(y[te], minlength=8) / len(te) - share).max() < 0.01


def test_bad_splits(df):
    with pytest.raises(ConfigError, match="split: 'runs' is not allowed"):
        split_indices(df, "runs")
    with pytest.raises(DatasetError, match="missing columns needed for a world split: run_id"):
        split_indices(df.drop(columns=["run_id"]), "world")
    with pytest.raises(DatasetError, match="at least 2 runs"):
        split_indices(df[df["run_id"] == 0], "world")


# ----------------------------------------------------------------------------- scores

def test_scores_on_hand_built_predictions():
    y_true = np.array([0, 0, 2, 2, 4, 6])
    y_pred = np.array([0, 1, 2, 3, 5, 6])
    masks = np.array([0b1, 0b11, 0b100, 0b100, 0b110000, 0b1000000])  # row 1: moves 0 and 1 optimal
    s = score_predictions(y_true, y_pred, masks)
    assert s["accuracy"] == pytest.approx(3 / 6)
    assert s["optimal_move_accuracy"] == pytest.approx(5 / 6)  # rows 0, 1, 2, 4, 5
    cm = np.array(s["confusion_matrix"])
    assert cm.shape == (8, 8) and cm.sum() == 6 and cm[0, 0] == 1 and cm[0, 1] == 1 and cm[2, 3] == 1
    assert s["per_class"]["N"] == {"precision": 1.0, "recall": 0.5, "support": 2}
    assert s["per_class"]["NE"]["precision"] == 0.0 and s["per_class"]["W"]["recall"] == 1.0
    assert list(optimal_hits([0, 1, 7, -1], [0b10, 0b10, 0b10000000, 0xFF])) == [False, True, True, False]


def test_goal_closest_labels_pick_an_optimal_move_nearest_the_bearing():
    t = pd.DataFrame({"optimal_actions": [0b11, 0b11, 0b10000001, 0b100],
                      "goal_direction": [0.0, np.pi / 4 - 0.01, 7 * np.pi / 4 + 0.1, 0.0]})
    assert list(goal_closest_labels(t)) == [0, 1, 7, 2]


def test_goal_closest_labels_break_an_exact_tie_to_the_lowest_index():
    # bearing exactly 7*pi/4 lies pi/4 from N (0) and from W (6); the rounding of the two gaps
    # differs by 1e-15, and the tie goes to the lowest index, as in the evaluation expert
    t = pd.DataFrame({"optimal_actions": [0b1000001, 0b1000001, 0b10100],  # N|W, N|W, E|S
                      "goal_direction": [7 * np.pi / 4, 7 * np.pi / 4 - 1e-6, np.pi]})
    assert list(goal_closest_labels(t)) == [0, 6, 4]


# ----------------------------------------------------------------------------- training

def test_train_and_score_world_split(df):
    cfg = TrainConfig(model="nb", features="dist+dir", split="world", seed=5)
    r = train_and_score(df, cfg)
    s = r.summary()
    for key in ("model", "features", "split", "accuracy", "optimal_move_accuracy", "fit_seconds", "n_train", "n_test"):
        assert key in s
    assert s["n_train"] + s["n_test"] == len(df) and s["n_train_runs"] + s["n_test_runs"] == 200
    assert 0.3 < s["accuracy"] < s["optimal_move_accuracy"] < 1.0
    assert json.loads(json.dumps(s)) == s


def test_same_seed_same_metrics(df):
    cfg = TrainConfig(model="rf", features="dist+dir", split="row", seed=2, params={"n_estimators": 20})
    a, b = train_and_score(df, cfg, n_jobs=1), train_and_score(df, cfg, n_jobs=2)
    assert a.metrics == b.metrics
    c = train_and_score(df, TrainConfig(model="rf", features="dist+dir", split="row", seed=3, params={"n_estimators": 20}))
    assert c.metrics != a.metrics


def test_goal_direction_helps_every_kind_of_model(df):
    for model in ("nb", "logreg"):
        no = train_and_score(df, TrainConfig(model=model, features="dist"))
        yes = train_and_score(df, TrainConfig(model=model, features="dist+dir-sincos"))
        assert yes.accuracy > no.accuracy + 0.2, model


@pytest.mark.parametrize("kw, field", [({"model": "cnn"}, "model"), ({"features": "all"}, "features"),
                                       ({"split": "time"}, "split"), ({"seed": -1}, "seed"),
                                       ({"test_size": 1.0}, "test_size"),
                                       ({"split": "world", "stratify": True}, "stratify")])
def test_bad_train_config(kw, field):
    with pytest.raises(ConfigError, match=f"^{field}: "):
        TrainConfig(**kw)


def test_missing_columns_are_named(df):
    with pytest.raises(DatasetError, match="missing columns needed to train and score .*: optimal_actions"):
        train_and_score(df.drop(columns=["optimal_actions"]), TrainConfig(model="nb"))


# ----------------------------------------------------------------------------- reproduce

PAPER_TEXT = Path("/work/shared/paper/learning-based-navigation.txt")


@pytest.mark.skipif(not PAPER_TEXT.is_file(), reason="the paper's text is not on this machine")
def test_paper_constants_match_the_papers_text():
    import re
    import unicodedata

    from gridnav.experiments.paper import PAPER_ROWS, PAPER_TABLE3, PAPER_TABLE4, TABLE3_COLUMNS
    from gridnav.models import PAPER_NAMES

    text = unicodedata.normalize("NFKD", PAPER_TEXT.read_text(encoding="utf-8"))
    text = "".join(ch for ch in text if not unicodedata.combining(ch))  # Naïve -> Naive
    lines = text.splitlines()
    head = next(i for i, line in enumerate(lines) if line.split("\t")[:1] == ["Model"] and "Dist_3k" in line)
    assert lines[head].split("\t")[1:5] == [c.label for c in TABLE3_COLUMNS]
    table3 = {}
    for line in lines[head + 1:head + 8]:
        name, *vals = line.split("\t")
        table3[name.strip()] = tuple(float(v) for v in vals[:4])
    assert table3 == {PAPER_NAMES[m]: v for m, v in PAPER_TABLE3.items()}
    table4 = []
    for line in lines:
        m = re.match(r"\s*([23])-layer MLP\t(\[[\d, ]+\]).*?(0\.\d{3})\s*$", line)
        if m:
            layers = tuple(int(x) for x in m.group(2).strip("[]").split(","))
            assert len(layers) == int(m.group(1))
            table4.append((layers, float(m.group(3))))
    assert tuple(table4) == PAPER_TABLE4
    counts = [int(c.replace(",", "")) for c in re.findall(r"runs \(([\d,]+) labelled", text)]
    assert counts == [PAPER_ROWS["paper-3k"]] * 2 + [PAPER_ROWS["paper-10k"], PAPER_ROWS["paper-10k-3walls"]]


def test_table3_pipeline_on_shrunken_datasets(tmp_path):
    from gridnav.experiments.reproduce import PAPER_TABLE3, TABLE3_COLUMNS, run_table3, write_table3

    seen = []
    res = run_table3(tmp_path / "data", models=("nb", "logreg"), splits=("row",), workers=1, runs=60,
                     progress=lambda d, t, m: seen.append((d, t, m)))
    assert [d for d, _, _ in seen] == list(range(1, 12)) and seen[-1][1] == 11  # 8 fits, 2 relabelled, 1 unscaled
    out = write_table3(res, tmp_path / "rep")
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == ["table3.csv", "table3.json", "table3.md", "table3.png"]
    rows = pd.read_csv(out["paths"]["csv"])
    assert len(rows) == 8 and {"paper", "ours", "difference"} <= set(rows.columns)
    nb = rows[(rows.model == "nb") & (rows.column == "Dist_3k")].iloc[0]
    assert nb.paper == 0.233 and rows[(rows.model == "logreg") & (rows.column == "Dist+Dir_10k")].iloc[0].paper == 0.592
    recs = {(r["model"], r["column"]): r["accuracy"] for r in res["records"]}
    for _, row in rows.iterrows():  # the difference column is ours - paper, ours the run's own accuracy
        ci = [c.label for c in TABLE3_COLUMNS].index(row.column)
        assert row.ours == pytest.approx(recs[(row.model, row.column)], abs=5e-5)
        assert row.difference == pytest.approx(recs[(row.model, row.column)] - PAPER_TABLE3[row.model][ci], abs=5e-5)
    md = out["paths"]["md"].read_text()
    import re

    assert re.search(r"\| Naive Bayes \| (\*\*)?0\.233 / 0\.\d{3} / [+-]0\.\d{3}", md)
    assert "shrunken run" in md and "table3.png" in md
    assert out["paths"]["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a later world-split run merges into the same report
    res2 = run_table3(tmp_path / "data", models=("nb",), splits=("world",), workers=1, runs=60, sensitivity=False)
    merged = write_table3(res2, tmp_path / "rep")["result"]
    assert merged["splits"] == ["row", "world"] and len(merged["records"]) == 12
    assert "The honest table: world split" in (tmp_path / "rep" / "table3.md").read_text()
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == [
        "paper-10k-3walls-60runs.parquet", "paper-10k-60runs.parquet", "paper-3k-60runs.parquet"]


def test_table3_follows_the_papers_protocol(tmp_path):
    """Every model standardised; the MLP is scikit-learn's (100, 50), adam, max_iter 500, no early
    stopping; the split is train_test_split(test_size=0.2, random_state=42), unstratified."""
    from sklearn.model_selection import train_test_split
    from sklearn.neural_network import MLPClassifier
    from sklearn.preprocessing import StandardScaler

    from gridnav.experiments.jobs import _split
    from gridnav.experiments.reproduce import run_table3
    from gridnav.experiments.training import paper_mlp

    pipe = paper_mlp()
    assert isinstance(pipe.steps[0][1], StandardScaler) and isinstance(pipe.steps[-1][1], MLPClassifier)
    p = pipe.steps[-1][1].get_params()
    assert (p["hidden_layer_sizes"], p["solver"], p["max_iter"], p["early_stopping"], p["activation"]) == \
        ((100, 50), "adam", 500, False, "relu")
    res = run_table3(tmp_path / "data", models=("mlp", "rf"), splits=("row",), workers=1, runs=30, sensitivity=False)
    assert all(r["scale"] is True for r in res["records"])
    mlps = [r for r in res["records"] if r["model"] == "mlp"]
    assert len(mlps) == 4 and all(r["protocol"] == "paper" and r["epochs"] >= 1 for r in mlps)
    path = res["datasets"]["paper-3k"]["path"]
    n = res["datasets"]["paper-3k"]["rows"]
    tr, te = _split(path, "row", 42)
    want_tr, want_te = train_test_split(np.arange(n), test_size=0.2, random_state=42)
    assert np.array_equal(tr, want_tr) and np.array_equal(te, want_te)


@pytest.mark.slow
def test_table4_pipeline_in_worker_processes(tmp_path):
    from gridnav.experiments.reproduce import PAPER_TABLE4, run_table4, table4_checks, write_table4

    res = run_table4(tmp_path / "data", workers=2, runs=40, max_epochs=2, seed_repeats=1, overfit_check=True)
    assert len(res["records"]) == 12 and len(res["seed_repeats"]) == 1 and len(res["no_early_stopping"]) == 3
    assert len(res["early_stopped"]) == 12
    assert all(r["params"]["early_stopping"] is False for r in res["no_early_stopping"])
    assert [tuple(r["params"]["hidden_layers"]) for r in res["records"]] == [lay for lay, _ in PAPER_TABLE4]
    assert [tuple(r["params"]["hidden_layers"]) for r in res["early_stopped"]] == [lay for lay, _ in PAPER_TABLE4]
    # the paper's way: scikit-learn's MLP, no validation hold-out, every epoch of its budget
    assert all(r["protocol"] == "paper" and r["params"]["max_iter"] == 2 and r["epochs"] == 2 for r in res["records"])
    assert all("protocol" not in r and r["epochs"] <= 2 for r in res["early_stopped"])
    assert res["seed_repeats"][0]["protocol"] == "paper" and res["seed_repeats"][0]["seed"] == 43
    again = run_table4(tmp_path / "data", workers=1, runs=40, max_epochs=2, seed_repeats=1)
    assert [r["accuracy"] for r in again["records"]] == [r["accuracy"] for r in res["records"]]  # workers don't matter
    checks = table4_checks(res)
    assert {c["claim"] for c in checks} >= {"best 2-layer >= best 3-layer", "mean 2-layer >= mean 3-layer"}
    assert all(c["paper_holds"] in ("yes", "no", "within noise") for c in checks)
    out = write_table4(res, tmp_path / "rep")
    md = out["paths"]["md"].read_text()
    assert "| 2-layer MLP | [64, 32] | 0.846 |" in md and "## Without early stopping" in md
    assert "holds (gridnav, early-stopped)" in md
    rows = pd.read_csv(out["paths"]["csv"])
    assert sorted(rows.protocol.value_counts().items()) == [("gridnav-early-stopped", 12), ("paper", 12)]


def test_table4_verdicts_respect_the_noise():
    from gridnav.experiments.reproduce import PAPER_TABLE4, table4_checks, table4_noise

    recs = [{"params": {"hidden_layers": list(lay)}, "split": "row", "accuracy": acc, "n_test": 23642}
            for lay, acc in PAPER_TABLE4]
    result = {"records": recs, "seed_repeats": []}
    assert table4_noise(result) == pytest.approx(2 * np.sqrt(2) * np.sqrt(0.8279 * 0.1721 / 23642), rel=1e-2)
    verdicts = {c["claim"]: c["paper_holds"] for c in table4_checks(result)}
    assert verdicts["mean 2-layer >= mean 3-layer"] == "yes"               # 0.835 vs 0.820
    assert verdicts["best 2-layer >= best 3-layer"] == "within noise"      # 0.846 vs 0.842
    assert verdicts["funnel [64, 32, 16] >= expanding [16, 32, 64]"] == "within noise"
    assert verdicts["the four widest nets score below every other"] == "yes"
    # ours: [64, 32] far below the rest, so two of our verdicts differ from the paper's
    recs[[lay for lay, _ in PAPER_TABLE4].index((64, 32))]["accuracy"] = 0.790
    ours = {c["claim"]: c for c in table4_checks(result)}
    assert ours["[64, 32] is the best architecture"]["paper_holds"] == "within noise"  # 0.846 vs 0.844
    assert ours["[64, 32] is the best architecture"]["ours_holds"] == "no"
    assert ours["[64, 32] is the best architecture"]["ours_diff"] == pytest.approx(0.790 - 0.844)
    assert ours["funnel [64, 32] >= expanding [32, 64]"]["ours_holds"] == "no"
    assert ours["best 2-layer >= best 3-layer"]["ours_holds"] == "within noise"  # now [32, 64] 0.844 vs 0.842
    assert ours["the four widest nets score below every other"]["ours_holds"] == "no"  # 0.808 > 0.790
    recs[[lay for lay, _ in PAPER_TABLE4].index((64, 32))]["accuracy"] = 0.846
    result["seed_repeats"] = [{"accuracy": 0.846 - 0.05}]  # a huge seed spread swamps every difference
    assert {c["ours_holds"] for c in table4_checks(result)} == {"within noise"}


# ----------------------------------------------------------------------------- CLI

def run_main(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_train_writes_model_and_json(data_file, tmp_path, capsys):
    rc, out, err = run_main(capsys, "train", "--data", data_file, "--model", "xgb", "--features", "dist+dir",
                            "--split", "world", "--seed", 4, "--param", "n_estimators=20",
                            "--out", tmp_path / "m", "--json", tmp_path / "m.json")
    assert rc == 0, err
    rec = json.loads((tmp_path / "m.json").read_text())
    assert {"model", "features", "split", "accuracy", "optimal_move_accuracy", "fit_seconds", "n_train",
            "n_test"} <= set(rec)
    assert (rec["model"], rec["features"], rec["split"]) == ("xgb", "dist+dir", "world")
    assert "accuracy" in out and str(tmp_path / "m") in out
    loaded = load_model(tmp_path / "m")
    assert loaded.train_config["seed"] == 4 and loaded.train_config["params"] == {"n_estimators": 20}
    rc, out, err = run_main(capsys, "score", "--model", tmp_path / "m", "--data", data_file, "--features", "dist+dir")
    assert rc == 0 and "xgb (dist+dir)" in out


@pytest.mark.parametrize("argv, needle", [
    (["--model", "forest"], "model: 'forest' is not allowed"),
    (["--model", "rf", "--features", "everything"], "features: 'everything' is not allowed"),
    (["--model", "rf", "--split", "time"], "split: 'time' is not allowed"),
    (["--model", "rf", "--param", "depth"], "--param: 'depth' is not key=value"),
    (["--model", "rf", "--param", "depth=3"], "rf parameter: 'depth' is not allowed"),
])
def test_cli_train_bad_input(argv, needle, data_file, tmp_path, capsys):
    rc, out, err = run_main(capsys, "train", "--data", data_file, *argv, "--out", tmp_path / "m", "--json", tmp_path / "j.json")
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert _files(tmp_path) == []


def test_cli_train_data_without_needed_columns(df, tmp_path, capsys):
    df.drop(columns=["sensor_5"]).to_parquet(tmp_path / "a.parquet")
    df.drop(columns=["optimal_actions"]).to_parquet(tmp_path / "b.parquet")
    for name, needle in (("a.parquet", "missing columns: sensor_5"), ("b.parquet", "missing columns needed to train")):
        rc, _, err = run_main(capsys, "train", "--data", tmp_path / name, "--model", "nb", "--out", tmp_path / "m")
        assert rc == 2 and needle in err.strip().splitlines()[-1] and "Traceback" not in err
        assert not (tmp_path / "m").exists()


def test_cli_model_from_another_feature_set(data_file, tmp_path, capsys):
    rc, _, err = run_main(capsys, "train", "--data", data_file, "--model", "nb", "--features", "dist",
                          "--out", tmp_path / "m")
    assert rc == 0, err
    rc, out, err = run_main(capsys, "score", "--model", tmp_path / "m", "--data", data_file, "--features",
                            "dist+dir", "--json", tmp_path / "s.json")
    assert rc == 2 and err.strip() == f"gridnav: error: model: '{tmp_path / 'm'}' was trained on feature set 'dist', not 'dist+dir'"
    assert not (tmp_path / "s.json").exists()
    from gridnav.evaluate import ModelPolicy  # closed-loop evaluation refuses the mismatch too
    from gridnav.errors import FeatureSetMismatchError

    policy = ModelPolicy(load_model(tmp_path / "m"), feature_set="dist+dir")
    obs = generate_dataset(DatasetConfig(runs=2, seed=1))
    with pytest.raises(FeatureSetMismatchError, match="expects the 9 columns of feature set 'dist'"):
        policy.act(obs, None)


def test_cli_score_refuses_a_pickle(data_file, tmp_path, capsys):
    import pickle

    (tmp_path / "model.pkl").write_bytes(pickle.dumps({"not": "a model"}))
    rc, _, err = run_main(capsys, "score", "--model", tmp_path / "model.pkl", "--data", data_file)
    assert rc == 2 and "is a pickle; gridnav refuses to load pickles" in err


def test_cli_reproduce_bad_input(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    for argv, needle in ((["table5"], "'table5' is not table3 or table4"),
                         (["table3", "--split", "diag"], "--split: 'diag'"),
                         (["table3", "--models", "rf,cnn"], "model: 'cnn' is not allowed"),
                         (["table3", "--out", tmp_path / "f"], "exists and is not a folder"),
                         (["table4", "--models", "rf"], "only with table3"),
                         (["table3", "--overfit-check"], "only with table4")):
        rc, _, err = run_main(capsys, "reproduce", *argv, "--data-dir", tmp_path / "data")
        assert rc == 2 and needle in err, (argv, err)
    assert not (tmp_path / "data").exists()


@pytest.mark.slow
def test_cli_reproduce_table3_smoke(tmp_path, capsys):
    rc, out, err = run_main(capsys, "reproduce", "table3", "--models", "nb", "--runs", 40, "--workers", 1,
                            "--out", tmp_path / "rep", "--data-dir", tmp_path / "data")
    assert rc == 0, err
    assert "# Table 3, reproduced" in out and err.count("Naive Bayes") == 0 and "nb Dist_3k row" in err
    assert (tmp_path / "rep" / "table3.md").is_file()


def test_example_runs_headless_in_seconds(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "train_and_score.py"), "--runs", "80",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=300,
                          env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert "world split" in proc.stdout and "reloaded model predicts identically: True" in proc.stdout


def test_flush_denormals_makes_subnormals_zero_inside_only():
    """The paper's MLP trains inside flush_denormals (its dead units decay into subnormals,
    which made the wide nets' epochs several times slower): inside, arithmetic that would give
    a subnormal gives 0, and after it the thread computes as before."""
    pytest.importorskip("torch")
    from gridnav.experiments.training import flush_denormals

    tiny = np.array([np.finfo(np.float64).tiny])
    assert (tiny / 4)[0] > 0  # a subnormal
    with flush_denormals():
        assert (tiny / 4)[0] == 0 and (tiny * 0.5)[0] == 0
        assert (tiny * 2)[0] == 2 * np.finfo(np.float64).tiny  # normal numbers are untouched
    assert (tiny / 4)[0] > 0
    with pytest.raises(RuntimeError):
        with flush_denormals():
            raise RuntimeError("a failed fit")
    assert (tiny / 4)[0] > 0  # restored on failure too
