"""gridnav.models (registry, svc, persist, mlp): the seven classifiers, the torch MLP's estimator contract, the
exact SVM speed-ups, and safe saving / loading (tampering and pickles refused)."""

import hashlib
import json
import pickle
import warnings

import numpy as np
import pytest

from gridnav import DatasetConfig, generate_dataset
from gridnav.errors import ConfigError, FeatureSetMismatchError, ModelFileError
from gridnav.experiments.training import split_indices
from gridnav.features import feature_matrix
from gridnav.models import (MANIFEST, MODEL_NAMES, SKOPS_TRUSTED, final_estimator, fit_model, load_model, make_model,
                            model_name_of, predict_model, save_model)
from gridnav.models.mlp import TorchMLPClassifier
from gridnav.models.persist import _canonical
from gridnav.models.svc import SKLEARN_TESTED, blas_predict_applies, svc_fast_path_available

FAST = {"mlp": {"max_epochs": 30, "learning_rate": 3e-3}, "xgb": {"n_estimators": 40}, "rf": {"n_estimators": 40}}
"""Smaller budgets than the paper's (100 trees) keep the suite fast; the families are the same."""


@pytest.fixture(scope="module")
def data():
    df = generate_dataset(DatasetConfig(runs=200, seed=5))
    X = feature_matrix(df, "dist+dir")
    y = df["action"].to_numpy().astype(np.int64)
    tr, te = split_indices(df, "row", 0.2, 0)
    return df, X, y, tr, te


@pytest.fixture(scope="module")
def fitted(data):
    _, X, y, tr, _ = data
    out = {}
    for name in MODEL_NAMES:
        m = make_model(name, random_state=0, n_jobs=1, **FAST.get(name, {}))
        out[name] = fit_model(m, X[tr], y[tr], n_jobs=1)
    return out


# ----------------------------------------------------------------------------- the zoo

@pytest.mark.parametrize("name", MODEL_NAMES)
def test_each_family_beats_chance_clearly(name, data, fitted):
    df, X, y, _, te = data
    pred = fitted[name].predict(X[te])
    acc = float(np.mean(pred == y[te]))
    majority = np.bincount(y[te]).max() / len(te)
    any_opt = float(np.mean((df["optimal_actions"].to_numpy()[te] >> pred) & 1))
    assert acc > 0.3 and acc > majority + 0.15, (name, acc, majority)
    assert any_opt > acc
    assert model_name_of(fitted[name]) == name


def test_make_model_structure_and_params():
    from sklearn.pipeline import Pipeline

    assert isinstance(make_model("svm"), Pipeline) and not isinstance(make_model("rf"), Pipeline)
    assert final_estimator(make_model("rf", n_estimators=7)).n_estimators == 7
    assert final_estimator(make_model("mlp", hidden_layers=(8, 4))).hidden_layers == (8, 4)
    assert final_estimator(make_model("xgb")).get_params()["eval_metric"] == "mlogloss"
    assert final_estimator(make_model("logreg")).max_iter == 1000
    assert final_estimator(make_model("knn")).n_neighbors == 5
    with pytest.raises(ConfigError, match="model: 'forest' is not allowed; expected one of rf, xgb"):
        make_model("forest")
    with pytest.raises(ConfigError, match="rf parameter: 'trees'"):
        make_model("rf", trees=3)


@pytest.mark.slow
def test_import_gridnav_stays_light():
    import subprocess
    import sys

    code = "import sys, gridnav, gridnav.models, gridnav.experiments.training, gridnav.models.mlp; print(sorted(m for m in ('torch', 'xgboost', 'sklearn.svm', 'matplotlib') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# ----------------------------------------------------------------------------- torch MLP

def _mlp(**kw):
    return TorchMLPClassifier(**{"hidden_layers": (16,), "max_epochs": 40, "learning_rate": 1e-2,
                                 "random_state": 0, **kw})


def test_mlp_is_deterministic_for_a_seed(data):
    _, X, y, tr, _ = data
    a = _mlp(random_state=3).fit(X[tr][:800], y[tr][:800])
    b = _mlp(random_state=3).fit(X[tr][:800], y[tr][:800])
    c = _mlp(random_state=4).fit(X[tr][:800], y[tr][:800])
    for wa, wb in zip(a.coefs_ + a.intercepts_, b.coefs_ + b.intercepts_):
        assert np.array_equal(wa, wb)
    assert not np.array_equal(a.coefs_[0], c.coefs_[0])
    assert a.loss_curve_ == b.loss_curve_


def test_mlp_leaves_global_random_state_alone():
    import torch

    torch.manual_seed(0)
    np.random.seed(0)
    want = (torch.rand(1).item(), np.random.rand())
    torch.manual_seed(0)
    np.random.seed(0)
    _mlp(max_epochs=2).fit(np.random.default_rng(1).random((60, 3)), np.arange(60) % 3)
    assert (torch.rand(1).item(), np.random.rand()) == want


def test_mlp_early_stopping_keeps_the_best_epoch(data):
    _, X, y, tr, _ = data
    m = _mlp(hidden_layers=(32, 16), max_epochs=200, patience=3).fit(X[tr], y[tr])
    assert m.n_epochs_ < 200 and m.best_epoch_ == m.n_epochs_ - 3
    assert m.best_validation_loss_ == pytest.approx(min(m.validation_loss_curve_))
    assert m.device_ in ("cpu", "cuda")
    assert [w.shape for w in m.coefs_] == [(10, 32), (32, 16), (16, 8)]


def test_mlp_rejects_bad_parameters():
    for kw in ({"hidden_layers": (0,)}, {"learning_rate": 0}, {"validation_fraction": 1.5}, {"device": "tpu"},
               {"num_threads": 0}):
        with pytest.raises(ValueError):
            _mlp(**kw).fit(np.zeros((10, 2)), np.arange(10) % 2)


def test_mlp_works_in_sklearn_tools(data):
    from sklearn.base import clone
    from sklearn.model_selection import cross_val_score

    _, X, y, tr, _ = data
    est = _mlp(max_epochs=10)
    assert clone(est).get_params() == est.get_params()
    scores = cross_val_score(make_model("mlp", max_epochs=30, learning_rate=1e-2, hidden_layers=(16,)),
                             X[tr][:900], y[tr][:900], cv=2)
    assert scores.shape == (2,) and scores.min() > 0.2


def _expected_failures():
    return {}


from sklearn.utils.estimator_checks import parametrize_with_checks  # noqa: E402


@parametrize_with_checks([_mlp()], expected_failed_checks=lambda est: _expected_failures())
def test_mlp_passes_sklearn_estimator_checks(estimator, check):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        check(estimator)


# ----------------------------------------------------------------------------- exact SVM speed-ups

def test_blas_svm_prediction_equals_libsvm(data, fitted):
    _, X, _, _, _ = data
    m = fitted["svm"]
    assert np.array_equal(predict_model(m, X), m.predict(X))


@pytest.mark.parametrize("version, ok", [("1.9.0", True), ("1.9.1", True), ("1.9.3.post1", True), ("1.8.2", False),
                                         ("1.10.0", False), ("2.0.0", False), ("1.9.0rc1", False),
                                         ("1.10.dev0", False), ("1", False), ("", False)])
def test_svc_speed_ups_are_gated_to_the_tested_scikit_learn_releases(version, ok):
    assert SKLEARN_TESTED == ((1, 9), (1, 10))
    assert svc_fast_path_available(version) is ok


def test_svc_speed_ups_fall_back_to_plain_svc_outside_the_gate(data, fitted, monkeypatch):
    import sklearn

    _, X, y, _, te = data
    inner = final_estimator(fitted["svm"])
    assert svc_fast_path_available() is True  # the scikit-learn this suite runs on is a tested one
    assert blas_predict_applies(inner)
    keep = np.isin(y, (0, 4))  # two classes: libsvm's one decision value, never the fast path
    assert not blas_predict_applies(make_model("svm")[-1].fit(X[keep][:400], y[keep][:400]))
    monkeypatch.setattr(sklearn, "__version__", "1.5.2")
    assert not svc_fast_path_available() and not blas_predict_applies(inner)
    assert np.array_equal(predict_model(fitted["svm"], X[te]), fitted["svm"].predict(X[te]))


def test_predict_model_passes_other_models_through(data, fitted):
    _, X, _, _, te = data
    for name in ("rf", "nb"):
        assert np.array_equal(predict_model(fitted[name], X[te]), fitted[name].predict(X[te]))


# ----------------------------------------------------------------------------- saving and loading

@pytest.mark.parametrize("name", MODEL_NAMES)
def test_save_load_predict_is_identical(name, data, fitted, tmp_path):
    df, X, _, _, te = data
    model = fitted[name]
    path = save_model(model, tmp_path / name, "dist+dir", train_config={"seed": 0, "model": name},
                      metrics={"accuracy": 0.5})
    loaded = load_model(path)
    assert (loaded.model_name, loaded.feature_set, loaded.n_features_in_) == (name, "dist+dir", 10)
    assert loaded.train_config == {"seed": 0, "model": name}
    assert np.array_equal(loaded.predict(X[te]), model.predict(X[te]))
    assert np.array_equal(loaded.predict_table(df.iloc[te]), model.predict(X[te]))
    assert np.array_equal(predict_model(loaded, X[te]), model.predict(X[te]))
    if name == "svm":
        with pytest.raises(AttributeError, match="no class probabilities"):
            loaded.predict_proba(X[te])
    else:
        assert np.array_equal(loaded.predict_proba(X[te]), model.predict_proba(X[te]))
    manifest = json.loads((path / MANIFEST).read_text())
    assert manifest["gridnav_version"] and manifest["versions"]["scikit-learn"]
    assert manifest["feature_names"][-1] == "goal_direction"
    weights = [f for f in manifest["files"]]
    assert len(weights) == 1 and weights[0].split(".")[-1] in ("skops", "json", "safetensors")
    assert not any(p.suffix in (".pkl", ".joblib") for p in path.iterdir())


def test_saving_overwrites_a_model_but_not_other_folders(data, fitted, tmp_path):
    p = save_model(fitted["nb"], tmp_path / "m", "dist+dir")
    save_model(fitted["rf"], p, "dist+dir")  # replaces the model in place
    assert load_model(p).model_name == "rf"
    other = tmp_path / "photos"
    other.mkdir()
    (other / "cat.jpg").write_bytes(b"x")
    with pytest.raises(ModelFileError, match="not empty and holds no gridnav model"):
        save_model(fitted["nb"], other, "dist+dir")
    with pytest.raises(FeatureSetMismatchError, match="takes 10 features, but feature set 'dist' has 9"):
        save_model(fitted["nb"], tmp_path / "x", "dist")
    assert not (tmp_path / "x").exists()
    with pytest.raises(ModelFileError, match="not fitted"):
        save_model(make_model("nb"), tmp_path / "y", "dist+dir")


def _rehash(path):
    """Forge a consistent manifest for whatever the weights now are (an attacker's move)."""
    m = json.loads((path / MANIFEST).read_text())
    m.pop("manifest_sha256")
    for fname in m["files"]:
        m["files"][fname]["sha256"] = hashlib.sha256((path / fname).read_bytes()).hexdigest()
    m["manifest_sha256"] = hashlib.sha256(_canonical(m)).hexdigest()
    (path / MANIFEST).write_text(json.dumps(m))


@pytest.mark.parametrize("name", ["rf", "xgb", "mlp"])
def test_tampered_weights_are_refused(name, fitted, tmp_path):
    path = save_model(fitted[name], tmp_path / name, "dist+dir")
    wfile = next(p for p in path.iterdir() if p.name != MANIFEST)
    raw = bytearray(wfile.read_bytes())
    raw[len(raw) // 2] ^= 0x01
    wfile.write_bytes(bytes(raw))
    with pytest.raises(ModelFileError, match="does not match its recorded sha256"):
        load_model(path)


def test_tampered_manifest_is_refused(fitted, tmp_path):
    path = save_model(fitted["nb"], tmp_path / "nb", "dist+dir")
    m = json.loads((path / MANIFEST).read_text())
    m["feature_set"] = "dist"
    (path / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(ModelFileError, match="manifest was modified"):
        load_model(path)


def test_pickles_are_refused(fitted, tmp_path):
    pkl = tmp_path / "model.pkl"
    pkl.write_bytes(pickle.dumps(fitted["nb"]))
    with pytest.raises(ModelFileError, match="is a pickle; gridnav refuses to load pickles"):
        load_model(pkl)
    folder = tmp_path / "old"
    folder.mkdir()
    (folder / "model.joblib").write_bytes(pickle.dumps(fitted["nb"]))
    with pytest.raises(ModelFileError, match="is a pickle"):
        load_model(folder)
    # a pickle renamed into a real model folder, with a forged (consistent) manifest
    path = save_model(fitted["nb"], tmp_path / "nb", "dist+dir")
    (path / "model.skops").write_bytes(pickle.dumps(fitted["nb"], protocol=4))
    _rehash(path)
    with pytest.raises(ModelFileError, match="is a pickle"):
        load_model(path)


def test_skops_types_outside_the_allowlist_are_refused(data, tmp_path):
    import os

    import skops.io as sio
    from sklearn.naive_bayes import GaussianNB
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import FunctionTransformer

    _, X, y, _, _ = data
    evil = make_pipeline(FunctionTransformer(os.system), GaussianNB())  # would run a shell command on use
    path = save_model(make_model("nb").fit(X, y), tmp_path / "nb", "dist+dir")
    sio.dump(evil, path / "model.skops")
    _rehash(path)
    with pytest.raises(ModelFileError, match="outside gridnav's allowlist: posix.system"):
        load_model(path)
    assert not any("system" in t for t in SKOPS_TRUSTED)


def test_loaded_model_refuses_another_feature_set(data, fitted, tmp_path):
    df, X, _, _, _ = data
    loaded = load_model(save_model(fitted["rf"], tmp_path / "rf", "dist+dir"))
    with pytest.raises(FeatureSetMismatchError, match="expects the 10 columns of feature set 'dist\\+dir', got 9"):
        loaded.predict(feature_matrix(df, "dist"))
    with pytest.raises(FeatureSetMismatchError, match="got 11"):
        loaded.predict(feature_matrix(df, "dist+dir-sincos"))
    with pytest.raises(FeatureSetMismatchError, match="trained on feature set 'dist\\+dir', not 'dist'"):
        loaded.check_feature_set("dist")
    loaded.check_feature_set("dist+dir")


def test_bad_model_paths(tmp_path):
    with pytest.raises(ModelFileError, match="no such file"):
        load_model(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ModelFileError, match="holds no manifest.json"):
        load_model(tmp_path / "empty")
    (tmp_path / "notes.txt").write_text("hi")
    with pytest.raises(ModelFileError, match="not a gridnav model folder"):
        load_model(tmp_path / "notes.txt")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / MANIFEST).write_text("{not json")
    with pytest.raises(ModelFileError, match="not a readable manifest"):
        load_model(tmp_path / "junk")


def test_jsonable_makes_strict_json():
    from gridnav.files import jsonable

    value = {"a": np.float32(0.5), 3: (np.int64(2), float("nan")), "arr": np.array([1.0, np.inf, -np.inf]),
             "ok": np.bool_(True), "s": "x", "none": None}
    out = jsonable(value)
    assert out == {"a": 0.5, "3": [2, None], "arr": [1.0, None, None], "ok": True, "s": "x", "none": None}
    assert type(out["a"]) is float and type(out["3"][0]) is int and type(out["ok"]) is bool
    json.dumps(out, allow_nan=False)


def test_manifest_is_strict_json_with_nan_metrics(fitted, tmp_path):
    path = save_model(fitted["nb"], tmp_path / "nb", "dist+dir", train_config={"seed": np.int64(3)},
                      metrics={"accuracy": np.float64(0.5), "optimal_move_accuracy": float("nan")})
    manifest = json.loads((path / MANIFEST).read_text(), parse_constant=lambda c: pytest.fail(f"{c} in manifest"))
    assert manifest["metrics"] == {"accuracy": 0.5, "optimal_move_accuracy": None}
    assert load_model(path).train_config == {"seed": 3}
