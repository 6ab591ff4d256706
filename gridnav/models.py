"""The paper's seven classifiers behind one scikit-learn interface, and safe saving and loading.

``make_model(name)`` builds an unfitted estimator (a scikit-learn ``Pipeline`` where the inputs
are standardised first); ``fit_model`` / ``predict_model`` run it with the exact speed-ups this
module knows: the RBF SVM's one-vs-one sub-problems trained in parallel threads (bit-identical
to a plain ``fit``), and its decision values computed with matrix products (the same model;
labels identical to libsvm's ``predict`` on every row checked).

=======  ==================================================================  ========
name     estimator                                                           scaled
=======  ==================================================================  ========
rf       RandomForestClassifier(n_estimators=100)                            no
xgb      XGBClassifier(n_estimators=100, objective multi:softprob, mlogloss)  no
logreg   LogisticRegression(lbfgs, multinomial, max_iter=1000)               yes
svm      SVC(kernel="rbf", gamma="scale", C=1)                               yes
nb       GaussianNB()                                                        no
knn      KNeighborsClassifier(n_neighbors=5)                                 yes
mlp      TorchMLPClassifier(hidden_layers=(100, 50))  (gridnav.mlp)          yes
=======  ==================================================================  ========

"scaled" means a ``StandardScaler`` step first. The paper's code fed raw features to every model;
with its published numbers, standardising logreg/svm/knn/mlp reproduces them better (KNN on
raw radians scores 0.40 instead of the paper's 0.59 on Dist+Dir_3k) and the SVM and the
logistic regression converge several times faster. Trees and Gaussian NB do not depend on
feature scale.

Files (:func:`save_model` / :func:`load_model`): a folder with ``manifest.json`` (model name,
feature set and its column names, classes, training config, package versions, the sha256 of
every weights file and of the manifest itself) beside the weights: XGBoost's JSON model, a
safetensors file for the torch MLP (loaded with ``safetensors.numpy``, no code runs), or a skops
file for scikit-learn models, loaded only when every type in it is on :data:`SKOPS_TRUSTED`.
Pickles are refused. The hashes detect a modified or corrupted file; they are not a signature:
someone who rewrites the weights and the manifest together is not detected.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from . import __version__
from .errors import ConfigError, FeatureSetMismatchError, ModelFileError
from .features import FEATURE_SETS, check_feature_set, feature_matrix

MODEL_NAMES: tuple[str, ...] = ("rf", "xgb", "logreg", "svm", "nb", "knn", "mlp")
"""CLI names of the seven classifiers, in the paper's order of description."""

PAPER_NAMES: dict[str, str] = {
    "rf": "Random Forest", "xgb": "XGBoost", "logreg": "Logistic Regression",
    "svm": "Support Vector Machine", "nb": "Naive Bayes", "knn": "K-Nearest Neighbors",
    "mlp": "Neural Network (MLP)",
}
"""Display names as the paper's Table 3 writes them."""

SCALED: frozenset[str] = frozenset({"logreg", "svm", "knn", "mlp"})
"""Models built as Pipeline(StandardScaler, estimator)."""

MANIFEST = "manifest.json"
FORMAT = "gridnav-model"
FORMAT_VERSION = 1
PICKLE_SUFFIXES = (".pkl", ".pickle", ".joblib", ".pt", ".pth", ".sav")

SKOPS_TRUSTED: tuple[str, ...] = (
    "sklearn.pipeline.Pipeline",
    "sklearn.preprocessing._data.StandardScaler",
    "sklearn.ensemble._forest.RandomForestClassifier",
    "sklearn.tree._classes.DecisionTreeClassifier",
    "sklearn.tree._tree.Tree",
    "sklearn.linear_model._logistic.LogisticRegression",
    "sklearn.svm._classes.SVC",
    "sklearn.naive_bayes.GaussianNB",
    "sklearn.neighbors._classification.KNeighborsClassifier",
    "sklearn.neighbors._kd_tree.KDTree",
    "sklearn.neighbors._ball_tree.BallTree",
    "sklearn.metrics._dist_metrics.EuclideanDistance64",
    "numpy.random._mt19937.MT19937",
    "numpy.random.mtrand.RandomState",
    "builtins.slice",
)
"""The only types a skops file may hold for :func:`load_model` to open it (everything the seven
models need; numpy arrays and Python builtins are skops' own defaults)."""


# -- building ---------------------------------------------------------------------------------
def check_model_name(name: str) -> str:
    """``name`` if it is one of :data:`MODEL_NAMES`; ConfigError listing them otherwise."""
    if name not in MODEL_NAMES:
        raise ConfigError("model", name, "one of " + ", ".join(MODEL_NAMES))
    return name


def _estimator(name: str, random_state, n_jobs):
    if name == "rf":
        from sklearn.ensemble import RandomForestClassifier

        return RandomForestClassifier(n_estimators=100, random_state=random_state, n_jobs=n_jobs)
    if name == "xgb":
        from xgboost import XGBClassifier

        return XGBClassifier(n_estimators=100, objective="multi:softprob", eval_metric="mlogloss",
                             tree_method="hist", random_state=random_state, n_jobs=n_jobs)
    if name == "logreg":
        from sklearn.linear_model import LogisticRegression

        return LogisticRegression(solver="lbfgs", max_iter=1000, random_state=random_state)
    if name == "svm":
        from sklearn.svm import SVC

        return SVC(kernel="rbf", gamma="scale", C=1.0, cache_size=500, random_state=random_state)
    if name == "nb":
        from sklearn.naive_bayes import GaussianNB

        return GaussianNB()
    if name == "knn":
        from sklearn.neighbors import KNeighborsClassifier

        return KNeighborsClassifier(n_neighbors=5, n_jobs=n_jobs)
    from .mlp import TorchMLPClassifier

    return TorchMLPClassifier(hidden_layers=(100, 50), random_state=random_state)


def default_n_jobs() -> int:
    """Worker threads to use: every core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def make_model(name: str, random_state: int | None = 0, n_jobs: int | None = None, scale: bool | None = None,
               **params):
    """An unfitted estimator for model ``name`` (see the module table).

    ``params`` override the final estimator's parameters (e.g. ``n_estimators=10`` for rf,
    ``hidden_layers=(64, 32)`` for mlp); an unknown one raises ConfigError naming the allowed
    ones. ``scale`` overrides whether a StandardScaler comes first (default: :data:`SCALED`).
    ``n_jobs`` (default 1) goes to the models that take it: on a shared machine OpenMP
    threads that spin-wait can make a second thread ruinous (XGBoost with 2 threads took 44-62 s
    where 1 thread took 1 s, under load; ``OMP_WAIT_POLICY=PASSIVE`` set before the process
    starts cures it), so parallelism is opt-in here and comes from worker processes in
    :mod:`gridnav.reproduce`.
    """
    check_model_name(name)
    n_jobs = 1 if n_jobs is None else n_jobs
    est = _estimator(name, random_state, n_jobs)
    if params:
        allowed = sorted(est.get_params(deep=False))
        bad = [k for k in params if k not in allowed]
        if bad:
            raise ConfigError(f"{name} parameter", bad[0], "one of " + ", ".join(allowed))
        est.set_params(**params)
    if (name in SCALED) if scale is None else scale:
        from sklearn.pipeline import Pipeline
        from sklearn.preprocessing import StandardScaler

        return Pipeline([("scaler", StandardScaler()), (name, est)])
    return est


def final_estimator(model):
    """The last step of a Pipeline, or the model itself."""
    steps = getattr(model, "steps", None)
    return steps[-1][1] if steps else model


def model_name_of(model) -> str:
    """The CLI name of a model built by :func:`make_model` (ConfigError for anything else)."""
    est = final_estimator(model)
    cls = type(est).__name__
    names = {"RandomForestClassifier": "rf", "XGBClassifier": "xgb", "LogisticRegression": "logreg",
             "SVC": "svm", "GaussianNB": "nb", "KNeighborsClassifier": "knn", "TorchMLPClassifier": "mlp"}
    if cls not in names:
        raise ConfigError("model", cls, "an estimator built by gridnav.models.make_model")
    return names[cls]


# -- exact speed-ups --------------------------------------------------------------------------
def _svc_pairwise_ok(svc) -> bool:
    return (svc.kernel in ("rbf", "linear", "poly", "sigmoid") and svc.class_weight is None
            and svc.probability in (False, "deprecated") and svc.decision_function_shape == "ovr"
            and not svc.break_ties)


def _fit_svc_pairwise(svc, X, y, n_jobs: int):
    """Fit ``svc`` (an unweighted C-SVC) exactly as ``svc.fit(X, y)`` would, training libsvm's
    k(k-1)/2 one-vs-one sub-problems in ``n_jobs`` threads (libsvm releases the GIL).

    libsvm solves pair (i, j) on the rows of class i then class j, each in their original order,
    with class i as +1; a binary SVC on that same row order solves the identical problem, so
    the assembled model (support vectors, dual coefficients, intercepts) is bit-for-bit the
    model a serial fit produces (``tests/test_models.py`` checks every fitted array).
    """
    from sklearn.base import clone
    from sklearn.utils import check_random_state
    from sklearn.utils.validation import validate_data

    X, y = validate_data(svc, X, y, dtype=np.float64, order="C", accept_sparse=False)
    y = svc._validate_targets(y)  # sets classes_ and class_weight_; y -> class index as float
    y_idx = y.astype(np.int64)
    k = len(svc.classes_)
    if k < 3:
        return svc.fit(X, svc.classes_[y_idx])
    if isinstance(svc.gamma, str):
        var = X.var()
        gamma = 1.0 / (X.shape[1] * var) if var != 0 else 1.0
        if svc.gamma == "auto":
            gamma = 1.0 / X.shape[1]
    else:
        gamma = float(svc.gamma)
    members = [np.flatnonzero(y_idx == c) for c in range(k)]
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]

    def fit_pair(pair):
        i, j = pair
        rows = np.concatenate([members[i], members[j]])
        sub = clone(svc).set_params(gamma=gamma)
        return sub.fit(X[rows], (y_idx[rows] == j).astype(np.int64))

    order = sorted(range(len(pairs)), key=lambda p: -(len(members[pairs[p][0]]) + len(members[pairs[p][1]])))
    with ThreadPoolExecutor(max_workers=max(1, n_jobs)) as pool:
        fitted = dict(zip(order, pool.map(fit_pair, [pairs[p] for p in order])))
    subs = [fitted[p] for p in range(len(pairs))]

    nonzero = [np.zeros(len(m), dtype=bool) for m in members]
    for (i, j), sub in zip(pairs, subs):
        s = sub.support_
        ci = len(members[i])
        nonzero[i][s[s < ci]] = True
        nonzero[j][s[s >= ci] - ci] = True
    positions = [np.flatnonzero(nz) for nz in nonzero]
    n_sv = np.array([len(p) for p in positions], dtype=np.int32)
    start = np.concatenate([[0], np.cumsum(n_sv)[:-1]])
    rank = []
    for c in range(k):
        r = np.full(len(members[c]), -1, dtype=np.int64)
        r[positions[c]] = np.arange(n_sv[c])
        rank.append(r)
    dual = np.zeros((k - 1, int(n_sv.sum())), dtype=np.float64)
    intercept = np.empty(len(pairs), dtype=np.float64)
    n_iter = np.empty(len(pairs), dtype=subs[0].n_iter_.dtype)
    status = 0
    for p, ((i, j), sub) in enumerate(zip(pairs, subs)):
        s, a = sub.support_, sub._dual_coef_[0]
        ci = len(members[i])
        on_i = s < ci
        dual[j - 1, start[i] + rank[i][s[on_i]]] = a[on_i]
        dual[i, start[j] + rank[j][s[~on_i] - ci]] = a[~on_i]
        intercept[p] = sub._intercept_[0]
        n_iter[p] = sub.n_iter_[0]
        status = max(status, int(sub.fit_status_))
    support = np.concatenate([members[c][positions[c]] for c in range(k)]).astype(subs[0].support_.dtype)

    check_random_state(svc.random_state).randint(np.iinfo("i").max)  # the draw a serial fit makes
    svc._sparse = False
    svc._effective_probability = False
    svc._gamma = gamma
    svc.support_ = support
    svc.support_vectors_ = X[support]
    svc._n_support = n_sv
    svc.dual_coef_ = dual
    svc._dual_coef_ = dual
    svc.intercept_ = intercept
    svc._intercept_ = intercept.copy()
    svc._probA = np.empty(0, dtype=np.float64)
    svc._probB = np.empty(0, dtype=np.float64)
    svc.fit_status_ = status
    svc._num_iter = n_iter
    svc.n_iter_ = n_iter
    svc.shape_fit_ = X.shape
    svc._warn_from_fit_status()
    return svc


def fit_model(model, X, y, n_jobs: int | None = None):
    """``model.fit(X, y)``, with the RBF SVM's one-vs-one pairs trained in ``n_jobs`` threads
    (default 1; same result, bit for bit). Returns the fitted model."""
    from sklearn.svm import SVC

    n_jobs = 1 if n_jobs is None else n_jobs
    est = final_estimator(model)
    if isinstance(est, SVC) and n_jobs > 1 and _svc_pairwise_ok(est):
        Xt = X
        for _, step in getattr(model, "steps", [])[:-1]:
            Xt = step.fit_transform(Xt, y)
        _fit_svc_pairwise(est, Xt, y, n_jobs)
        return model
    return model.fit(X, y)


def _svc_ovo_decision(svc, X, block: int = 512) -> np.ndarray:
    """libsvm's one-vs-one decision values of an RBF ``svc`` for rows X, (N, k(k-1)/2), computed
    with matrix products (the same sums, in another order: equal to libsvm's to ~1e-12)."""
    sv = svc.support_vectors_
    n_sv = svc._n_support
    start = np.concatenate([[0], np.cumsum(n_sv)[:-1]])
    k = len(n_sv)
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
    coef = np.zeros((sv.shape[0], len(pairs)))
    for p, (i, j) in enumerate(pairs):
        si = slice(start[i], start[i] + n_sv[i])
        sj = slice(start[j], start[j] + n_sv[j])
        coef[si, p] = svc._dual_coef_[j - 1, si]
        coef[sj, p] = svc._dual_coef_[i, sj]
    sv_sq = np.einsum("ij,ij->i", sv, sv)
    out = np.empty((X.shape[0], len(pairs)))
    for b in range(0, X.shape[0], block):
        xb = X[b:b + block]
        d2 = xb @ sv.T
        d2 *= -2.0
        d2 += sv_sq[None, :]
        d2 += np.einsum("ij,ij->i", xb, xb)[:, None]
        np.maximum(d2, 0.0, out=d2)
        d2 *= -svc._gamma
        np.exp(d2, out=d2)
        out[b:b + block] = d2 @ coef
    out += svc._intercept_[None, :]
    return out


def _svc_predict_blas(svc, X) -> np.ndarray:
    """``svc.predict(X)`` for an RBF C-SVC with three or more classes: libsvm's vote (pair (i, j)
    votes i when its decision value is > 0, else j; the first class with most votes wins) over
    decision values from :func:`_svc_ovo_decision`. 5-10x faster than libsvm's per-row loop."""
    dec = _svc_ovo_decision(svc, X)
    k = len(svc.classes_)
    votes = np.zeros((X.shape[0], k), dtype=np.int64)
    p = 0
    for i in range(k):
        for j in range(i + 1, k):
            pos = dec[:, p] > 0
            votes[:, i] += pos
            votes[:, j] += ~pos
            p += 1
    return svc.classes_[np.argmax(votes, axis=1)]


def predict_model(model, X, n_jobs: int | None = None) -> np.ndarray:
    """``model.predict(X)`` (``model`` fitted, or a :class:`LoadedModel`).

    For an RBF SVM with three or more classes the decision values come from blocked matrix
    products (``n_jobs`` BLAS threads, default 1) instead of libsvm's row-by-row kernel loop: the same model
    and the same sums, rounded differently (~1e-12), so the labels agree with ``predict``
    except on a row whose decision value is that close to 0 (``tests/test_models.py`` checks
    equality on a generated dataset; the reproduction reports how many rows differ: none so far).
    """
    from sklearn.svm import SVC

    est = getattr(model, "estimator", model)  # a LoadedModel holds its estimator
    inner = final_estimator(est)
    if not (isinstance(inner, SVC) and inner.kernel == "rbf" and len(inner.classes_) > 2):
        return model.predict(X)
    Xt = model._check_X(X) if isinstance(model, LoadedModel) else X
    for _, step in getattr(est, "steps", [])[:-1]:
        Xt = step.transform(Xt)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1 if n_jobs is None else n_jobs, user_api="blas"):
        return _svc_predict_blas(inner, np.ascontiguousarray(Xt, dtype=np.float64))


# -- files ------------------------------------------------------------------------------------
def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _canonical(d: dict) -> bytes:
    return json.dumps(d, sort_keys=True, separators=(",", ":")).encode()


def _versions() -> dict:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("numpy", "scikit-learn", "xgboost", "torch", "skops", "safetensors"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            try:
                out[pkg] = md.version(pkg + "-cpu")
            except md.PackageNotFoundError:
                out[pkg] = None
    return out


def _jsonable(v):
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    return v


def _write_weights(model, name: str, folder: Path) -> tuple[str, dict]:
    """Write the weights into ``folder``; returns (kind, extra manifest fields)."""
    est = final_estimator(model)
    if name == "xgb":
        est.save_model(str(folder / "model.json"))
        return "xgboost-json", {}
    if name == "mlp":
        from safetensors.numpy import save_file

        tensors = {}
        steps = getattr(model, "steps", [])
        scaler = steps[0][1] if len(steps) == 2 else None
        if scaler is not None:
            tensors["scaler.mean"] = np.asarray(scaler.mean_, dtype=np.float64)
            tensors["scaler.scale"] = np.asarray(scaler.scale_, dtype=np.float64)
            tensors["scaler.var"] = np.asarray(scaler.var_, dtype=np.float64)
        for i, (w, b) in enumerate(zip(est.coefs_, est.intercepts_)):
            tensors[f"layers.{i}.weight"] = np.ascontiguousarray(w)
            tensors[f"layers.{i}.bias"] = np.ascontiguousarray(b)
        save_file(tensors, str(folder / "model.safetensors"))
        params = {k: _jsonable(v) for k, v in est.get_params().items()}
        fitted = {"n_epochs_": int(est.n_epochs_), "best_epoch_": int(est.best_epoch_),
                  "best_validation_loss_": est.best_validation_loss_, "device_": est.device_,
                  "n_layers": len(est.coefs_), "scaled": scaler is not None,
                  "scaler_n_samples_seen_": int(scaler.n_samples_seen_) if scaler is not None else None}
        return "torch-mlp-safetensors", {"estimator_params": params, "estimator_fitted": fitted}
    import skops.io as sio

    sio.dump(model, folder / "model.skops")
    return "skops", {}


def save_model(model, directory, feature_set: str, train_config: dict | None = None,
               model_name: str | None = None, metrics: dict | None = None) -> Path:
    """Save a fitted model into folder ``directory`` (created; replaced atomically if it already
    holds a gridnav model; refused if it holds anything else). Returns the folder's path."""
    from sklearn.utils.validation import check_is_fitted

    names = check_feature_set(feature_set)
    name = check_model_name(model_name) if model_name is not None else model_name_of(model)
    est = final_estimator(model)
    try:
        check_is_fitted(est)
    except Exception:
        raise ModelFileError(f"model: the {name} model is not fitted; nothing to save") from None
    n_in = getattr(model, "n_features_in_", None) or getattr(est, "n_features_in_", None)
    if n_in is not None and int(n_in) != len(names):
        raise FeatureSetMismatchError(
            f"model: the {name} model takes {int(n_in)} features, but feature set {feature_set!r} has {len(names)}")
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise ModelFileError(f"out: {str(directory)!r} is a file; give a folder for the model")
    if directory.is_dir() and any(directory.iterdir()) and not (directory / MANIFEST).is_file():
        raise ModelFileError(f"out: {str(directory)!r} is not empty and holds no gridnav model; refusing to overwrite it")
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", suffix=".part", dir=directory.parent))
    try:
        kind, extra = _write_weights(model, name, tmp)
        files = {p.name: {"sha256": _sha256(p), "bytes": p.stat().st_size}
                 for p in sorted(tmp.iterdir()) if p.is_file()}
        classes = getattr(est, "classes_", None)
        manifest = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "kind": kind, "model_name": name,
            "feature_set": feature_set, "feature_names": list(names), "n_features": len(names),
            "classes": _jsonable(np.asarray(classes)) if classes is not None else None,
            "train_config": _jsonable(train_config or {}), "metrics": _jsonable(metrics or {}),
            "gridnav_version": __version__, "versions": _versions(), "files": files, **extra,
        }
        manifest["manifest_sha256"] = hashlib.sha256(_canonical(manifest)).hexdigest()
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        if directory.exists():
            old = directory.with_name(f".{directory.name}.old-{os.getpid()}")
            os.replace(directory, old)
            os.replace(tmp, directory)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, directory)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory


def _looks_like_pickle(path: Path) -> bool:
    if path.suffix.lower() in PICKLE_SUFFIXES:
        return True
    try:
        with open(path, "rb") as fh:
            head = fh.read(2)
    except OSError:
        return False
    return len(head) == 2 and head[0] == 0x80 and 2 <= head[1] <= 5  # pickle protocol 2..5 header


def _refuse_pickle(path: Path):
    raise ModelFileError(
        f"model: {str(path)!r} is a pickle; gridnav refuses to load pickles because loading one can "
        "run arbitrary code (save models with gridnav's save_model / `gridnav train`)")


class LoadedModel:
    """A model read by :func:`load_model`: the fitted estimator plus what its manifest says.

    ``predict`` / ``predict_proba`` take the (N, F) matrix of :attr:`feature_set` (as built by
    ``feature_matrix(table, loaded.feature_set)``) and refuse a matrix of another width with
    :class:`FeatureSetMismatchError`; ``predict_table`` builds the matrix itself.
    """

    def __init__(self, estimator, manifest: dict, path: Path):
        self.estimator = estimator
        self.manifest = manifest
        self.path = path
        self.model_name: str = manifest["model_name"]
        self.feature_set: str = manifest["feature_set"]
        self.feature_names: list[str] = list(manifest["feature_names"])
        self.n_features_in_: int = int(manifest["n_features"])
        self.train_config: dict = manifest.get("train_config", {})
        self.classes_ = getattr(final_estimator(estimator), "classes_", None)

    def __repr__(self):
        return f"LoadedModel({self.model_name!r}, feature_set={self.feature_set!r}, path={str(self.path)!r})"

    def check_feature_set(self, name: str) -> None:
        """FeatureSetMismatchError unless the model was trained on feature set ``name``."""
        if name != self.feature_set:
            raise FeatureSetMismatchError(
                f"model: {str(self.path)!r} was trained on feature set {self.feature_set!r}, not {name!r}")

    def _check_X(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            got = X.shape[1] if X.ndim == 2 else f"shape {X.shape}"
            raise FeatureSetMismatchError(
                f"model: {str(self.path)!r} expects the {self.n_features_in_} columns of feature set "
                f"{self.feature_set!r}, got {got}")
        return X

    def predict(self, X) -> np.ndarray:
        """The predicted move (0..7) of each row."""
        return self.estimator.predict(self._check_X(X))

    def predict_proba(self, X) -> np.ndarray:
        """(N, n_classes) class probabilities (columns in ``classes_`` order)."""
        if not hasattr(self.estimator, "predict_proba"):
            raise AttributeError(f"model: the {self.model_name} model gives no class probabilities; use predict")
        return self.estimator.predict_proba(self._check_X(X))

    def predict_table(self, table) -> np.ndarray:
        """Predictions for a DataFrame or dict of columns (sensor_0..7, distance_to_goal, goal_direction)."""
        return self.predict(feature_matrix(table, self.feature_set))


def _read_manifest(folder: Path) -> dict:
    path = folder / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"model: {str(path)!r} is not a readable manifest ({type(exc).__name__})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ModelFileError(f"model: {str(path)!r} is not a gridnav model manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(f"model: {str(path)!r} has format_version {manifest.get('format_version')!r}; "
                             f"this gridnav reads {FORMAT_VERSION}")
    recorded = manifest.pop("manifest_sha256", None)
    if recorded != hashlib.sha256(_canonical(manifest)).hexdigest():
        raise ModelFileError(f"model: {str(path)!r} does not match its recorded sha256 (the manifest was modified)")
    for key in ("kind", "model_name", "feature_set", "feature_names", "n_features", "files"):
        if key not in manifest:
            raise ModelFileError(f"model: {str(path)!r} lacks the field {key!r}")
    if manifest["model_name"] not in MODEL_NAMES or manifest["feature_set"] not in FEATURE_SETS:
        raise ModelFileError(f"model: {str(path)!r} names an unknown model or feature set")
    return manifest


def _verify_files(folder: Path, manifest: dict) -> None:
    for fname, info in manifest["files"].items():
        p = folder / fname
        if Path(fname).name != fname or not p.is_file():
            raise ModelFileError(f"model: {str(p)!r} listed in the manifest is missing")
        if _looks_like_pickle(p):
            _refuse_pickle(p)
        if _sha256(p) != info.get("sha256"):
            raise ModelFileError(f"model: {str(p)!r} does not match its recorded sha256 (the file was modified or corrupted)")


def _load_skops(path: Path):
    import skops.io as sio

    try:
        untrusted = sio.get_untrusted_types(file=path)
    except Exception as exc:
        raise ModelFileError(f"model: {str(path)!r} is not a readable skops file ({type(exc).__name__})") from None
    outside = sorted(set(untrusted) - set(SKOPS_TRUSTED))
    if outside:
        raise ModelFileError(f"model: {str(path)!r} holds types outside gridnav's allowlist: {', '.join(outside)}")
    try:
        return sio.load(path, trusted=list(untrusted))
    except Exception as exc:
        raise ModelFileError(f"model: {str(path)!r} could not be loaded ({type(exc).__name__}: {exc})") from None


def _load_xgb(path: Path):
    from xgboost import XGBClassifier

    est = XGBClassifier()
    try:
        est.load_model(str(path))
    except Exception as exc:
        raise ModelFileError(f"model: {str(path)!r} is not a readable XGBoost JSON model ({type(exc).__name__})") from None
    return est


def _load_mlp(path: Path, manifest: dict):
    from safetensors.numpy import load_file

    from .mlp import TorchMLPClassifier

    try:
        t = load_file(str(path))
        fitted = manifest["estimator_fitted"]
        params = dict(manifest["estimator_params"])
        params["hidden_layers"] = tuple(params["hidden_layers"])
        est = TorchMLPClassifier(**params)
        n = int(fitted["n_layers"])
        est.coefs_ = [t[f"layers.{i}.weight"] for i in range(n)]
        est.intercepts_ = [t[f"layers.{i}.bias"] for i in range(n)]
    except Exception as exc:
        raise ModelFileError(f"model: {str(path)!r} is not a readable gridnav MLP ({type(exc).__name__}: {exc})") from None
    est.classes_ = np.asarray(manifest["classes"])
    est.n_features_in_ = int(manifest["n_features"])
    est.n_epochs_, est.best_epoch_ = fitted["n_epochs_"], fitted["best_epoch_"]
    est.best_validation_loss_, est.device_ = fitted["best_validation_loss_"], fitted["device_"]
    est.loss_curve_, est.validation_loss_curve_ = [], []
    if not fitted["scaled"]:
        return est
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    scaler = StandardScaler()
    scaler.mean_, scaler.scale_, scaler.var_ = t["scaler.mean"], t["scaler.scale"], t["scaler.var"]
    scaler.n_features_in_ = est.n_features_in_
    scaler.n_samples_seen_ = np.int64(fitted["scaler_n_samples_seen_"])
    return Pipeline([("scaler", scaler), ("mlp", est)])


def load_model(path) -> LoadedModel:
    """Read a model saved by :func:`save_model` (a folder, or its manifest.json).

    ModelFileError, one line, when the folder is missing or incomplete, a file does not match
    its recorded hash, the file is a pickle (refused: loading one runs code), or a skops file
    holds a type outside :data:`SKOPS_TRUSTED`.
    """
    path = Path(path)
    if not path.exists():
        raise ModelFileError(f"model: no such file or folder {str(path)!r}")
    if path.is_file():
        if _looks_like_pickle(path):
            _refuse_pickle(path)
        if path.name != MANIFEST:
            raise ModelFileError(f"model: {str(path)!r} is not a gridnav model folder (give the folder that holds {MANIFEST})")
        path = path.parent
    if not (path / MANIFEST).is_file():
        pickles = [p for p in sorted(path.iterdir()) if p.is_file() and _looks_like_pickle(p)]
        if pickles:
            _refuse_pickle(pickles[0])
        raise ModelFileError(f"model: {str(path)!r} holds no {MANIFEST}; not a gridnav model folder")
    manifest = _read_manifest(path)
    _verify_files(path, manifest)
    kind = manifest["kind"]
    if kind == "skops":
        est = _load_skops(path / "model.skops")
    elif kind == "xgboost-json":
        est = _load_xgb(path / "model.json")
    elif kind == "torch-mlp-safetensors":
        est = _load_mlp(path / "model.safetensors", manifest)
    else:
        raise ModelFileError(f"model: {str(path)!r} has unknown kind {kind!r}")
    if model_name_of(est) != manifest["model_name"]:
        raise ModelFileError(f"model: {str(path)!r} holds a {model_name_of(est)} model, but its manifest says {manifest['model_name']}")
    return LoadedModel(est, manifest, path)
