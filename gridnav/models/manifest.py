"""The fields of a model folder's manifest.json, each typed and ranged, checked against the
weights once they are loaded (:func:`gridnav.models.load_model` calls these)."""

from __future__ import annotations

import numpy as np

from ..errors import ModelFileError
from ..features import FEATURE_SETS, feature_columns, rays_of
from ..sensors import RAYS
from .mlp import TorchMLPClassifier
from .registry import MODEL_NAMES, final_estimator

KINDS = {"skops": "model.skops", "xgboost-json": "model.json", "torch-mlp-safetensors": "model.safetensors"}
"""Weights kind -> the one weights file of that kind."""

_FIELDS = ("format", "format_version", "kind", "model_name", "feature_set", "feature_names", "n_features",
           "classes", "train_config", "metrics", "gridnav_version", "versions", "files")
_MLP_FIELDS = ("estimator_params", "estimator_fitted")
_MLP_FITTED = {"n_epochs_": int, "best_epoch_": int, "best_validation_loss_": (float, int, type(None)),
               "device_": str, "n_layers": int, "scaled": bool, "scaler_n_samples_seen_": (int, type(None))}


def _is_int(v, lo=None, hi=None) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and (lo is None or v >= lo) and (hi is None or v <= hi)


def check_manifest(manifest: dict, path) -> None:
    """Every field of a manifest (without its manifest_sha256) typed and ranged, no field
    missing or unknown; ModelFileError naming the first bad field."""
    def bad(name, why):
        return ModelFileError(f"model: {str(path)!r} field {name!r} {why}")

    kind = manifest.get("kind")
    fields = _FIELDS + (_MLP_FIELDS if kind == "torch-mlp-safetensors" else ())
    for name in sorted(set(manifest) - set(fields)):
        raise bad(name, "is unknown")
    for name in fields:
        if name not in manifest:
            raise bad(name, "is missing")
    m = manifest
    if not _is_int(m["format_version"]):
        raise bad("format_version", f"is {m['format_version']!r}, not an integer")
    if not isinstance(kind, str) or kind not in KINDS:
        raise bad("kind", f"is {kind!r}, not one of {', '.join(KINDS)}")
    if m["model_name"] not in MODEL_NAMES:
        raise bad("model_name", f"is {m['model_name']!r}, not one of {', '.join(MODEL_NAMES)}")
    want_kind = {"xgb": "xgboost-json", "mlp": "torch-mlp-safetensors"}.get(m["model_name"], "skops")
    if kind != want_kind:
        raise bad("kind", f"is {kind!r}, but a {m['model_name']} model is saved as {want_kind!r}")
    if not isinstance(m["feature_set"], str) or m["feature_set"] not in FEATURE_SETS:
        raise bad("feature_set", f"is {m['feature_set']!r}, not one of {', '.join(FEATURE_SETS)}")
    rays = rays_of(m["feature_names"]) if isinstance(m["feature_names"], list) else 0
    if rays not in RAYS:
        raise bad("feature_names", f"holds {rays} sensor columns, not 8, 16 or 32")
    names = feature_columns(m["feature_set"], rays)
    if m["feature_names"] != names:
        raise bad("feature_names", f"is not the columns of feature set {m['feature_set']!r}")
    if not _is_int(m["n_features"]) or m["n_features"] != len(names):
        raise bad("n_features", f"is {m['n_features']!r}; feature set {m['feature_set']!r} has {len(names)}")
    classes = m["classes"]
    if (not isinstance(classes, list) or not classes or not all(_is_int(c, 0, 7) for c in classes)
            or classes != sorted(set(classes))):
        raise bad("classes", "is not an increasing list of distinct moves 0..7")
    for name in ("train_config", "metrics", "versions"):
        if not isinstance(m[name], dict):
            raise bad(name, "is not an object")
    if not isinstance(m["gridnav_version"], str):
        raise bad("gridnav_version", "is not a string")
    for pkg, version in m["versions"].items():
        if version is not None and not isinstance(version, str):
            raise bad("versions", f"holds {pkg!r}: {version!r}, not a version string")
    files = m["files"]
    if not isinstance(files, dict) or set(files) != {KINDS[kind]}:
        raise bad("files", f"does not list exactly the weights file {KINDS[kind]!r}")
    for fname, info in files.items():
        if (not isinstance(info, dict) or set(info) != {"sha256", "bytes"} or not isinstance(info["sha256"], str)
                or len(info["sha256"]) != 64 or any(ch not in "0123456789abcdef" for ch in info["sha256"])
                or not _is_int(info["bytes"], 0)):
            raise bad("files", f"entry {fname!r} is not {{sha256: 64 hex digits, bytes: an integer >= 0}}")
    if kind == "torch-mlp-safetensors":
        _check_mlp_fields(m, bad)


def _check_mlp_fields(m: dict, bad) -> None:
    params, fitted = m["estimator_params"], m["estimator_fitted"]
    if not isinstance(params, dict):
        raise bad("estimator_params", "is not an object")
    allowed = TorchMLPClassifier().get_params()
    for key in sorted(set(params) ^ set(allowed)):
        raise bad("estimator_params", f"{'lacks' if key in allowed else 'has the unknown key'} {key!r}")
    if not isinstance(params["hidden_layers"], list) or not all(_is_int(w, 1) for w in params["hidden_layers"]):
        raise bad("estimator_params", "hidden_layers is not a list of positive widths")
    try:
        TorchMLPClassifier(**{**params, "hidden_layers": tuple(params["hidden_layers"])})._check_params()
    except (TypeError, ValueError) as exc:
        raise bad("estimator_params", f"is not valid ({exc})") from None
    if not isinstance(fitted, dict) or set(fitted) != set(_MLP_FITTED):
        raise bad("estimator_fitted", f"does not hold exactly {', '.join(_MLP_FITTED)}")
    for key, types in _MLP_FITTED.items():
        v = fitted[key]
        if not isinstance(v, types) or (isinstance(v, bool) and types is not bool):
            raise bad("estimator_fitted", f"{key} is {v!r}, of the wrong type")
        if (isinstance(v, int) and not isinstance(v, bool) and not 0 <= v <= 2**62) or \
                (isinstance(v, float) and not np.isfinite(v)) or (isinstance(v, str) and len(v) > 32):
            raise bad("estimator_fitted", f"{key} is {v!r}, out of range")
    if fitted["n_layers"] != len(params["hidden_layers"]) + 1:
        raise bad("estimator_fitted", f"n_layers is {fitted['n_layers']}, but hidden_layers has "
                                      f"{len(params['hidden_layers'])} layers (+1 output)")
    if fitted["scaled"] != (fitted["scaler_n_samples_seen_"] is not None):
        raise bad("estimator_fitted", "scaled and scaler_n_samples_seen_ disagree")


def check_shapes(est, manifest: dict, path) -> None:
    """The loaded weights agree with the manifest: input width and classes."""
    inner = final_estimator(est)
    n_in = getattr(inner, "n_features_in_", None)
    if n_in is not None and int(n_in) != manifest["n_features"]:
        raise ModelFileError(f"model: {str(path)!r} field 'n_features' is {manifest['n_features']}, "
                             f"but the weights take {int(n_in)} features")
    classes = getattr(inner, "classes_", None)
    if classes is None or [int(c) for c in np.asarray(classes)] != manifest["classes"]:
        raise ModelFileError(f"model: {str(path)!r} field 'classes' does not match the classes of the weights")
