"""An exact speed-up of scikit-learn's RBF ``SVC`` prediction, used only on the scikit-learn
releases it was checked against (:data:`SKLEARN_TESTED`; libsvm's own ``predict`` elsewhere).

:func:`svc_predict_blas` computes the one-vs-one decision values by blocked matrix products and
applies libsvm's vote; the labels equal libsvm's ``predict`` (the sums are rounded differently,
~1e-12; 0 of 23,738 Dist+Dir_10k test rows differ). It reads four private fitted attributes of
``SVC`` (``_n_support``, ``_dual_coef_``, ``_intercept_``, ``_gamma``), which scikit-learn may
rename in any release, hence the gate. ``benchmarks/bench_models.py --svc-gain`` measures the
gain (about 2.4x less CPU per prediction on Dist+Dir_10k, scikit-learn 1.9.1).

A parallel one-vs-one fit (libsvm's pairs trained in threads and assembled into the private
attributes of a fitted ``SVC``) was dropped: it wrote fifteen private attributes, only
``gridnav train --jobs N`` could use it, and its wall-clock gain did not show on the 2-core
machine it was measured on.
"""

from __future__ import annotations

import numpy as np

SKLEARN_TESTED: tuple[tuple[int, int], tuple[int, int]] = ((1, 9), (1, 10))
"""scikit-learn releases ``[low, high)`` (major, minor) the speed-up is used on: checked on 1.9.1
(``tests/test_models.py``: labels equal to libsvm's); its patch releases are assumed to keep
SVC's private attributes."""


def _release(version: str) -> tuple[int, int] | None:
    """(major, minor) of a final release string such as "1.9.1"; None for a pre-release, a dev
    build or anything unparsable (not a release the speed-up was checked on)."""
    parts = version.split(".")
    if len(parts) < 2 or not all(p.isdigit() for p in parts[:3]):
        return None
    return int(parts[0]), int(parts[1])


def svc_fast_path_available(version: str | None = None) -> bool:
    """Whether scikit-learn ``version`` (default: the installed one) lies in :data:`SKLEARN_TESTED`."""
    if version is None:
        import sklearn

        version = sklearn.__version__
    release = _release(version)
    return release is not None and SKLEARN_TESTED[0] <= release < SKLEARN_TESTED[1]


def _is_svc(est) -> bool:
    from sklearn.svm import SVC

    return isinstance(est, SVC)


def blas_predict_applies(est) -> bool:
    """True when :func:`gridnav.models.predict_model` predicts with :func:`svc_predict_blas`: a
    fitted RBF SVC with three or more classes, on a tested scikit-learn."""
    return (_is_svc(est) and est.kernel == "rbf" and len(getattr(est, "classes_", ())) > 2
            and svc_fast_path_available())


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


def svc_predict_blas(svc, X) -> np.ndarray:
    """``svc.predict(X)`` for an RBF C-SVC with three or more classes: libsvm's vote (pair (i, j)
    votes i when its decision value is > 0, else j; the first class with most votes wins) over
    decision values from :func:`_svc_ovo_decision`."""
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
