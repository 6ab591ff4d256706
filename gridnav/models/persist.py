"""Saving and loading fitted models in safe formats, with a manifest.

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
import platform
from pathlib import Path

import numpy as np

from .._version import __version__
from ..errors import FeatureSetMismatchError, ModelFileError
from ..features import check_feature_set, feature_columns, feature_matrix, rays_of
from ..sensors import RAYS
from ..files import atomic_folder, jsonable, read_json
from .manifest import check_manifest, check_shapes
from .mlp import TorchMLPClassifier
from .registry import check_model_name, final_estimator, model_name_of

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
        params = {k: jsonable(v) for k, v in est.get_params().items()}
        fitted = {"n_epochs_": int(est.n_epochs_), "best_epoch_": int(est.best_epoch_),
                  "best_validation_loss_": est.best_validation_loss_, "device_": est.device_,
                  "n_layers": len(est.coefs_), "scaled": scaler is not None,
                  "scaler_n_samples_seen_": int(scaler.n_samples_seen_) if scaler is not None else None}
        return "torch-mlp-safetensors", {"estimator_params": params, "estimator_fitted": fitted}
    import skops.io as sio

    sio.dump(model, folder / "model.skops")
    return "skops", {}


def save_model(model, directory, feature_set: str, train_config: dict | None = None,
               model_name: str | None = None, metrics: dict | None = None, rays: int | None = None) -> Path:
    """Save a fitted model into folder ``directory`` (created; replaced atomically if it already
    holds a gridnav model; refused if it holds anything else). Returns the folder's path.
    ``rays``: the sensors it was trained on (8, 16 or 32; None: read from the model's input
    width); the manifest's feature_names then list sensor_0 .. sensor_{rays-1}."""
    from sklearn.utils.validation import check_is_fitted

    names = check_feature_set(feature_set)
    name = check_model_name(model_name) if model_name is not None else model_name_of(model)
    est = final_estimator(model)
    try:
        check_is_fitted(est)
    except Exception:
        raise ModelFileError(f"model: the {name} model is not fitted; nothing to save") from None
    n_in = getattr(model, "n_features_in_", None) or getattr(est, "n_features_in_", None)
    if rays is None:
        wide = None if n_in is None else int(n_in) - len(names) + 8
        rays = wide if wide in RAYS else 8
    names = feature_columns(feature_set, rays)
    if n_in is not None and int(n_in) != len(names):
        raise FeatureSetMismatchError(
            f"model: the {name} model takes {int(n_in)} features, but feature set {feature_set!r} has {len(names)}")
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise ModelFileError(f"out: {str(directory)!r} is a file; give a folder for the model")
    if directory.is_dir() and any(directory.iterdir()) and not (directory / MANIFEST).is_file():
        raise ModelFileError(f"out: {str(directory)!r} is not empty and holds no gridnav model; refusing to overwrite it")
    with atomic_folder(directory) as tmp:
        kind, extra = _write_weights(model, name, tmp)
        files = {p.name: {"sha256": _sha256(p), "bytes": p.stat().st_size}
                 for p in sorted(tmp.iterdir()) if p.is_file()}
        classes = getattr(est, "classes_", None)
        manifest = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "kind": kind, "model_name": name,
            "feature_set": feature_set, "feature_names": list(names), "n_features": len(names),
            "classes": jsonable(np.asarray(classes)) if classes is not None else None,
            "train_config": jsonable(train_config or {}), "metrics": jsonable(metrics or {}),
            "gridnav_version": __version__, "versions": _versions(), "files": files, **extra,
        }
        manifest["manifest_sha256"] = hashlib.sha256(_canonical(manifest)).hexdigest()
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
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
        self.rays: int = rays_of(self.feature_names)
        """The sensors the model reads (8, 16 or 32): evaluate it with that many rays."""
        self.train_config: dict = manifest.get("train_config", {})
        self.classes_ = getattr(final_estimator(estimator), "classes_", None)

    def __repr__(self):
        return f"LoadedModel({self.model_name!r}, feature_set={self.feature_set!r}, path={str(self.path)!r})"

    def check_feature_set(self, name: str) -> None:
        """FeatureSetMismatchError unless the model was trained on feature set ``name``."""
        if name != self.feature_set:
            raise FeatureSetMismatchError(
                f"model: {str(self.path)!r} was trained on feature set {self.feature_set!r}, not {name!r}")

    def check_X(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            got = X.shape[1] if X.ndim == 2 else f"shape {X.shape}"
            raise FeatureSetMismatchError(
                f"model: {str(self.path)!r} expects the {self.n_features_in_} columns of feature set "
                f"{self.feature_set!r}, got {got}")
        return X

    def predict(self, X) -> np.ndarray:
        """The predicted move (0..7) of each row."""
        return self.estimator.predict(self.check_X(X))

    def predict_proba(self, X) -> np.ndarray:
        """(N, n_classes) class probabilities (columns in ``classes_`` order)."""
        if not hasattr(self.estimator, "predict_proba"):
            raise AttributeError(f"model: the {self.model_name} model gives no class probabilities; use predict")
        return self.estimator.predict_proba(self.check_X(X))

    def predict_table(self, table) -> np.ndarray:
        """Predictions for a DataFrame or dict of columns (sensor_0..7, distance_to_goal, goal_direction)."""
        return self.predict(feature_matrix(table, self.feature_set, self.rays))


def _read_manifest(folder: Path) -> dict:
    path = folder / MANIFEST
    manifest = read_json(path, ModelFileError, "manifest", "model")
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ModelFileError(f"model: {str(path)!r} is not a gridnav model manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(f"model: {str(path)!r} has format_version {manifest.get('format_version')!r}; "
                             f"this gridnav reads {FORMAT_VERSION}")
    recorded = manifest.pop("manifest_sha256", None)
    if recorded != hashlib.sha256(_canonical(manifest)).hexdigest():
        raise ModelFileError(f"model: {str(path)!r} does not match its recorded sha256 (the manifest was modified)")
    check_manifest(manifest, path)
    return manifest


def _verify_files(folder: Path, manifest: dict) -> None:
    for fname, info in manifest["files"].items():
        p = folder / fname
        if Path(fname).name != fname or not p.is_file():
            raise ModelFileError(f"model: {str(p)!r} listed in the manifest is missing")
        if _looks_like_pickle(p):
            _refuse_pickle(p)
        if _sha256(p) != info["sha256"]:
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

    try:
        t = load_file(str(path))
        fitted = manifest["estimator_fitted"]
        params = dict(manifest["estimator_params"])
        params["hidden_layers"] = tuple(params["hidden_layers"])
        est = TorchMLPClassifier(**params)
        n = int(fitted["n_layers"])
        want = {f"layers.{i}.{p}" for i in range(n) for p in ("weight", "bias")}
        if fitted["scaled"]:
            want |= {"scaler.mean", "scaler.scale", "scaler.var"}
        if set(t) != want:
            raise ValueError(f"the tensors are not {', '.join(sorted(want))}")
        est.coefs_ = [t[f"layers.{i}.weight"] for i in range(n)]
        est.intercepts_ = [t[f"layers.{i}.bias"] for i in range(n)]
        widths = [int(manifest["n_features"]), *params["hidden_layers"], len(manifest["classes"])]
        for i, (w, b) in enumerate(zip(est.coefs_, est.intercepts_)):
            if w.shape != (widths[i], widths[i + 1]) or b.shape != (widths[i + 1],):
                raise ValueError(f"layer {i} has shape {w.shape} + {b.shape}, expected "
                                 f"({widths[i]}, {widths[i + 1]}) + ({widths[i + 1]},)")
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ValueError(f"layer {i} holds NaN or infinite weights")
        if fitted["scaled"] and any(t[k].shape != (widths[0],) for k in ("scaler.mean", "scaler.scale", "scaler.var")):
            raise ValueError(f"the scaler's arrays are not of length {widths[0]}")
        if fitted["scaled"] and not (all(np.all(np.isfinite(t[k])) for k in ("scaler.mean", "scaler.scale", "scaler.var"))
                                     and np.all(t["scaler.scale"] > 0) and np.all(t["scaler.var"] >= 0)):
            raise ValueError("the scaler holds a non-finite value, a scale <= 0 or a negative variance")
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
    try:
        name = model_name_of(est)
    except Exception:
        raise ModelFileError(f"model: {str(path)!r} holds a {type(est).__name__}, not a gridnav model") from None
    if name != manifest["model_name"]:
        raise ModelFileError(f"model: {str(path)!r} holds a {name} model, but its manifest says {manifest['model_name']}")
    check_shapes(est, manifest, path / MANIFEST)
    return LoadedModel(est, manifest, path)
