"""The paper's seven classifiers behind one scikit-learn interface: building them by name,
fitting them, and predicting (with the exact SVM speed-up of :mod:`gridnav.models.svc`).

=======  ==================================================================  ========
name     estimator                                                           scaled
=======  ==================================================================  ========
rf       RandomForestClassifier(n_estimators=100)                            no
xgb      XGBClassifier(n_estimators=100, objective multi:softprob, mlogloss)  no
logreg   LogisticRegression(lbfgs, multinomial, max_iter=1000)               yes
svm      SVC(kernel="rbf", gamma="scale", C=1)                               yes
nb       GaussianNB()                                                        no
knn      KNeighborsClassifier(n_neighbors=5)                                 yes
mlp      TorchMLPClassifier(hidden_layers=(100, 50))  (gridnav.models.mlp)   yes
=======  ==================================================================  ========

"scaled" means a ``StandardScaler`` step first, as in the paper's code, which standardised the
features of all seven models (fitted on the training split); trees and Gaussian NB do not depend
on feature scale, so gridnav scales only the four models that do (raw radians cost KNN 0.17
on Dist+Dir_3k, and the SVM and the logistic regression converge several times faster scaled).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import ConfigError
from ..validate import MAX_MODEL_SEED, check_int
from .mlp import TorchMLPClassifier
from .svc import blas_predict_applies, svc_predict_blas

MODEL_NAMES: tuple[str, ...] = ("rf", "xgb", "logreg", "svm", "nb", "knn", "mlp")
"""CLI names of the seven classifiers, in the paper's order of description."""

SEQUENCE_MODEL_NAMES: tuple[str, ...] = ("gru",)
"""Models over an episode's observation history, outside the classifier interface above (one row
in, one move out): ``gru`` is :mod:`gridnav.models.gru` (trained by ``gridnav dagger --model gru``)."""

PAPER_NAMES: dict[str, str] = {
    "rf": "Random Forest", "xgb": "XGBoost", "logreg": "Logistic Regression",
    "svm": "Support Vector Machine", "nb": "Naive Bayes", "knn": "K-Nearest Neighbors",
    "mlp": "Neural Network (MLP)",
}
"""Display names as the paper's Table 3 writes them."""

SCALED: frozenset[str] = frozenset({"logreg", "svm", "knn", "mlp"})
"""Models built as Pipeline(StandardScaler, estimator)."""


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
    :mod:`gridnav.experiments.jobs`.
    """
    check_model_name(name)
    if random_state is not None:
        check_int("random_state", random_state, 0, MAX_MODEL_SEED)  # scikit-learn's bound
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


def fit_model(model, X, y, n_jobs: int | None = None):
    """``model.fit(X, y)``; returns the fitted model. ``n_jobs`` is accepted for symmetry with
    :func:`predict_model` and unused: a model's threads are set by ``make_model(n_jobs=...)``."""
    return model.fit(X, y)


def predict_model(model, X, n_jobs: int | None = None) -> np.ndarray:
    """``model.predict(X)`` (``model`` fitted, or a :class:`gridnav.models.LoadedModel`).

    For an RBF SVM with three or more classes (where
    :func:`gridnav.models.svc.blas_predict_applies`) the decision values come from blocked
    matrix products (``n_jobs`` BLAS threads, default 1) instead of libsvm's row-by-row kernel
    loop: the same model and the same sums, rounded differently (~1e-12), so the labels agree
    with ``predict`` except on a row whose decision value is that close to 0
    (``tests/test_models.py`` checks equality on a generated dataset).
    """
    est = getattr(model, "estimator", model)  # a LoadedModel holds its estimator ...
    inner = final_estimator(est)
    if not blas_predict_applies(inner):
        return model.predict(X)
    check = getattr(model, "check_X", None)  # ... and checks the width of X against its feature set
    Xt = check(X) if check is not None else X
    for _, step in getattr(est, "steps", [])[:-1]:
        Xt = step.transform(Xt)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1 if n_jobs is None else n_jobs, user_api="blas"):
        return svc_predict_blas(inner, np.ascontiguousarray(Xt, dtype=np.float64))
