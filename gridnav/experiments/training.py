"""Train-test splits, scores, and single training runs.

Splits (80/20 by default):

- ``row``: the paper's protocol, rows shuffled with ``train_test_split(random_state=seed)``. The
  paper says it stratified by action; its code did not, and its numbers come from the
  unstratified split, so that is the default (``stratify=True`` offers the other). It leaks:
  consecutive steps of one world land on both sides.
- ``world``: whole runs (``run_id``) go to one side, so no world is seen in training and
  testing alike: ``round(test_size * runs)`` runs, drawn with ``numpy.random.Generator(seed)``.

Scores: ``accuracy`` (the prediction is the move the dataset's expert chose), ``optimal_move_accuracy`` (the
prediction is any optimal move at that cell, from the ``optimal_actions`` bitmask), per-class
precision / recall / support, and the 8x8 confusion matrix (rows: the expert's move, columns: predicted).
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from ..directions import NAMES, closest_to_bearing
from ..errors import ConfigError, DatasetError
from ..features import FEATURE_SETS, NEEDED_COLUMNS, check_feature_set, feature_matrix
from ..models import check_model_name, fit_model, make_model, predict_model
from ..validate import MAX_MODEL_SEED, check_int

SPLITS: tuple[str, ...] = ("row", "world")
ProgressFn = Callable[[int, int, str], None]
"""``progress(done, total, message)``, called after each finished step of a long job."""


@dataclass(frozen=True)
class TrainConfig:
    """One training run. Validated on construction (ConfigError names the field)."""

    model: str = "rf"
    """Classifier: rf, xgb, logreg, svm, nb, knn or mlp."""
    features: str = "dist+dir"
    """Feature set (see gridnav.features.FEATURE_SETS)."""
    split: str = "row"
    """``row`` (the paper's protocol, leaks worlds) or ``world`` (by run_id)."""
    seed: int = 42
    """Seeds the split and the model (the paper used 42 for both)."""
    test_size: float = 0.2
    """Share of rows (row split) or runs (world split) held out, in (0, 1)."""
    stratify: bool = False
    """Row split only: stratify by action (the paper's text) instead of plain shuffling (its code)."""
    params: dict = field(default_factory=dict)
    """Overrides of the model's parameters, e.g. {"hidden_layers": [64, 32]}."""
    scale: bool | None = None
    """Standardise the features first (None: the model's default, gridnav.models.SCALED)."""

    def __post_init__(self):
        check_model_name(self.model)
        check_feature_set(self.features)
        if self.split not in SPLITS:
            raise ConfigError("split", self.split, "one of " + ", ".join(SPLITS))
        check_int("seed", self.seed, 0, MAX_MODEL_SEED)
        if isinstance(self.test_size, bool) or not isinstance(self.test_size, (int, float)) or not 0.0 < self.test_size < 1.0:
            raise ConfigError("test_size", self.test_size, "a number in (0, 1)")
        if self.stratify and self.split != "row":
            raise ConfigError("stratify", self.stratify, "False with split 'world' (runs are split, not rows)")
        if not isinstance(self.params, dict):
            raise ConfigError("params", self.params, "a dict of model parameters")
        if self.scale not in (None, True, False):
            raise ConfigError("scale", self.scale, "None, True or False")

    def to_dict(self) -> dict:
        return asdict(self)


def check_columns(table, columns, what: str) -> None:
    """DatasetError naming the columns of ``columns`` that ``table`` lacks."""
    missing = [c for c in columns if c not in table]
    if missing:
        raise DatasetError(f"data: missing columns needed {what}: {', '.join(missing)}")


def split_indices(table, split: str = "row", test_size: float = 0.2, seed: int = 42,
                  stratify: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(train, test) row indices of ``table`` under ``split`` (see the module docstring)."""
    if split not in SPLITS:
        raise ConfigError("split", split, "one of " + ", ".join(SPLITS))
    n = len(table)
    if split == "row":
        from sklearn.model_selection import train_test_split

        check_columns(table, ["action"] if stratify else [], "for a stratified row split")
        strat = np.asarray(table["action"]) if stratify else None
        tr, te = train_test_split(np.arange(n), test_size=test_size, random_state=seed, stratify=strat)
        return np.asarray(tr), np.asarray(te)
    check_columns(table, ["run_id"], "for a world split")
    runs = np.asarray(table["run_id"])
    ids = np.unique(runs)
    if len(ids) < 2:
        raise DatasetError(f"data: a world split needs at least 2 runs, the data holds {len(ids)}")
    n_test = min(max(1, int(round(test_size * len(ids)))), len(ids) - 1)
    rng = np.random.Generator(np.random.PCG64(seed))
    test_runs = rng.permutation(ids)[:n_test]
    is_test = np.isin(runs, test_runs)
    return np.flatnonzero(~is_test), np.flatnonzero(is_test)


def optimal_hits(pred, optimal_actions) -> np.ndarray:
    """Boolean per row: is move ``pred`` set in the row's ``optimal_actions`` bitmask?"""
    pred = np.asarray(pred, dtype=np.int64)
    mask = np.asarray(optimal_actions, dtype=np.int64)
    ok = (pred >= 0) & (pred < 8)
    return ok & (((mask >> np.clip(pred, 0, 7)) & 1) == 1)


def score_predictions(y_true, y_pred, optimal_actions=None) -> dict:
    """Strict and any-optimal accuracy, per-class precision/recall/support (by direction name),
    and the confusion matrix (list of 8 rows: true move, columns: predicted move)."""
    from sklearn.metrics import confusion_matrix, precision_recall_fscore_support

    y_true = np.asarray(y_true, dtype=np.int64)
    y_pred = np.asarray(y_pred, dtype=np.int64)
    labels = list(range(8))
    prec, rec, _, sup = precision_recall_fscore_support(y_true, y_pred, labels=labels, zero_division=0)
    out = {
        "accuracy": float(np.mean(y_true == y_pred)) if len(y_true) else float("nan"),
        "optimal_move_accuracy": (float(np.mean(optimal_hits(y_pred, optimal_actions)))
                                  if optimal_actions is not None and len(y_true) else None),
        "per_class": {NAMES[i]: {"precision": float(prec[i]), "recall": float(rec[i]), "support": int(sup[i])}
                      for i in labels},
        "confusion_matrix": confusion_matrix(y_true, y_pred, labels=labels).tolist(),
    }
    return out


@dataclass
class TrainResult:
    """What :func:`train_and_score` returns: the fitted model and its scores."""

    model: object
    config: TrainConfig
    metrics: dict
    fit_seconds: float
    predict_seconds: float
    n_train: int
    n_test: int
    n_train_runs: int
    n_test_runs: int
    fit_cpu_seconds: float = float("nan")
    """CPU seconds of this process during fit (all its threads): unlike wall time, it does not
    grow when other work shares the machine."""
    predict_cpu_seconds: float = float("nan")

    @property
    def accuracy(self) -> float:
        return self.metrics["accuracy"]

    @property
    def optimal_move_accuracy(self) -> float | None:
        return self.metrics["optimal_move_accuracy"]

    def summary(self) -> dict:
        """The flat record ``gridnav train --json`` writes."""
        c = self.config
        return {"model": c.model, "features": c.features, "split": c.split, "seed": c.seed,
                "test_size": c.test_size, "stratify": c.stratify, "params": c.params, "scale": c.scale,
                "accuracy": self.metrics["accuracy"],
                "optimal_move_accuracy": self.metrics["optimal_move_accuracy"],
                "fit_seconds": self.fit_seconds, "predict_seconds": self.predict_seconds,
                "fit_cpu_seconds": self.fit_cpu_seconds, "predict_cpu_seconds": self.predict_cpu_seconds,
                "n_train": self.n_train, "n_test": self.n_test,
                "n_train_runs": self.n_train_runs, "n_test_runs": self.n_test_runs,
                "per_class": self.metrics["per_class"], "confusion_matrix": self.metrics["confusion_matrix"]}


TRAIN_COLUMNS = list(dict.fromkeys(NEEDED_COLUMNS + ["action", "optimal_actions", "run_id"]))


PAPER_MLP_MAX_ITER = 500
"""Epochs at most of the paper's MLP (scikit-learn's ``max_iter``)."""


def paper_mlp(hidden_layers=(100, 50), seed: int = 42, max_iter: int = PAPER_MLP_MAX_ITER):
    """The paper's MLP: ``Pipeline(StandardScaler, MLPClassifier(hidden_layers, relu, adam,
    max_iter))`` of scikit-learn with its other defaults (batch 200, lr 1e-3, L2 1e-4) and NO
    early stopping: it trains on every training row until the training loss stops improving by
    1e-4 for 10 epochs, or ``max_iter`` epochs. (gridnav's own ``mlp`` is a torch net that
    early-stops on a validation hold-out; see :mod:`gridnav.models.mlp`.)"""
    from sklearn.neural_network import MLPClassifier
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    return Pipeline([("scaler", StandardScaler()),
                     ("mlp", MLPClassifier(hidden_layer_sizes=tuple(hidden_layers), activation="relu", solver="adam",
                                           max_iter=int(max_iter), random_state=seed))])


@contextmanager
def flush_denormals():
    """Subnormal floats count as zero in this thread while inside (x86 FTZ/DAZ, through
    ``torch.set_flush_denormal``; elsewhere, or without torch, nothing changes). For the
    paper's scikit-learn MLP: trained without early stopping, its dead units' weights and Adam
    moments decay into the subnormal range, where each arithmetic operation costs the CPU
    ~100 times more, so its epochs grow slower and slower ([256, 128, 64]: 1.2 s at the start,
    3.6 s by epoch 60). Its results stay the same: every cell of Tables 3 and 4 (accuracy,
    epochs, confusion matrix) came out identical with and without it; the nets' weights differ
    by at most 1e-298 (``benchmarks/bench_paper_mlp.py`` measures both)."""
    try:
        import torch
    except ImportError:  # pragma: no cover
        yield
        return
    on = torch.set_flush_denormal(True)
    try:
        yield
    finally:
        if on:
            torch.set_flush_denormal(False)


def train_and_score(table, config: TrainConfig, n_jobs: int | None = None, split=None, model=None) -> TrainResult:
    """Split ``table``, fit ``config.model`` on the training rows, score it on the test rows
    (``n_jobs`` threads for the models that use them, default 1).

    ``split`` may give precomputed (train, test) indices (the reproduction shares one split
    among all models of a column). ``model`` may give the unfitted estimator to use instead of
    ``make_model(config.model, ...)`` (e.g. :func:`paper_mlp`; ``config.params`` and
    ``config.scale`` are then not used). Needs the feature columns, action, optimal_actions, run_id.
    """
    check_columns(table, TRAIN_COLUMNS, f"to train and score (feature set {config.features!r})")
    X = feature_matrix(table, config.features)
    y = np.asarray(table["action"], dtype=np.int64)
    if split is None:
        split = split_indices(table, config.split, config.test_size, config.seed, config.stratify)
    tr, te = split
    if model is None:
        params = dict(config.params)
        if "hidden_layers" in params:
            params["hidden_layers"] = tuple(params["hidden_layers"])
        model = make_model(config.model, random_state=config.seed, n_jobs=n_jobs, scale=config.scale, **params)
    t0, c0 = time.perf_counter(), time.process_time()
    fit_model(model, X[tr], y[tr], n_jobs=n_jobs)
    t1, c1 = time.perf_counter(), time.process_time()
    pred = predict_model(model, X[te], n_jobs=n_jobs)
    t2, c2 = time.perf_counter(), time.process_time()
    metrics = score_predictions(y[te], pred, np.asarray(table["optimal_actions"])[te])
    runs = np.asarray(table["run_id"])
    return TrainResult(model, config, metrics, t1 - t0, t2 - t1, len(tr), len(te),
                       len(np.unique(runs[tr])), len(np.unique(runs[te])), c1 - c0, c2 - c1)


def goal_closest_labels(table) -> np.ndarray:
    """An alternative expert label per row: of the row's optimal moves, the one whose heading is
    nearest the goal bearing (:func:`gridnav.directions.closest_to_bearing`: ties within 1e-12 to
    the lowest index). Same optimal paths as A*, another tie-break; used to measure how much
    strict accuracy depends on the expert's tie-breaking."""
    check_columns(table, ["optimal_actions", "goal_direction"], "to relabel by goal direction")
    return closest_to_bearing(np.asarray(table["optimal_actions"], dtype=np.int64),
                              np.asarray(table["goal_direction"], dtype=np.float64))


__all__ = ["SPLITS", "TrainConfig", "TrainResult", "split_indices", "score_predictions", "optimal_hits",
           "train_and_score", "check_columns", "goal_closest_labels", "paper_mlp", "PAPER_MLP_MAX_ITER", "flush_denormals",
           "FEATURE_SETS"]
