"""Exact speed-ups of scikit-learn's RBF ``SVC``, used only on the scikit-learn releases they were
checked against (:data:`SKLEARN_TESTED`; plain ``SVC`` elsewhere).

- :func:`fit_svc_pairwise`: libsvm's k(k-1)/2 one-vs-one sub-problems trained in threads; the
  assembled model is bit-for-bit the model a serial ``fit`` gives.
- :func:`svc_predict_blas`: the one-vs-one decision values by blocked matrix products and
  libsvm's vote; labels equal to libsvm's ``predict`` (sums rounded differently, ~1e-12).

Both read and write SVC's private fitted attributes (``_n_support``, ``_dual_coef_``,
``_intercept_``, ``_gamma``, ``_validate_targets`` ...), which scikit-learn may rename in any
release, hence the gate. ``benchmarks/bench_models.py --svc-gain`` measures the gain.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

SKLEARN_TESTED: tuple[tuple[int, int], tuple[int, int]] = ((1, 9), (1, 10))
"""scikit-learn releases ``[low, high)`` (major, minor) the speed-ups were checked against
(``tests/test_models.py``: every fitted array bit-identical, labels equal to libsvm's)."""


def _release(version: str) -> tuple[int, int] | None:
    """(major, minor) of a final release string such as "1.9.1"; None for a pre-release, a dev
    build or anything unparsable (those are not the releases the speed-ups were checked on)."""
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


def pairwise_fit_applies(est, n_jobs: int) -> bool:
    """True when :func:`gridnav.models.fit_model` trains ``est`` with :func:`fit_svc_pairwise`:
    an unweighted C-SVC without probabilities, ``n_jobs`` > 1, on a tested scikit-learn."""
    return n_jobs > 1 and _is_svc(est) and _svc_pairwise_ok(est) and svc_fast_path_available()


def blas_predict_applies(est) -> bool:
    """True when :func:`gridnav.models.predict_model` predicts with :func:`svc_predict_blas`: a
    fitted RBF SVC with three or more classes, on a tested scikit-learn."""
    return (_is_svc(est) and est.kernel == "rbf" and len(getattr(est, "classes_", ())) > 2
            and svc_fast_path_available())


def _svc_pairwise_ok(svc) -> bool:
    return (svc.kernel in ("rbf", "linear", "poly", "sigmoid") and svc.class_weight is None
            and svc.probability in (False, "deprecated") and svc.decision_function_shape == "ovr"
            and not svc.break_ties)


def fit_svc_pairwise(svc, X, y, n_jobs: int):
    """Fit ``svc`` (an unweighted C-SVC) exactly as ``svc.fit(X, y)`` would, training libsvm's
    k(k-1)/2 one-vs-one sub-problems in ``n_jobs`` threads (libsvm releases the GIL).

    libsvm solves pair (i, j) on the rows of class i then class j, each in their original order,
    with class i as +1; a binary SVC on that same row order solves the identical problem, so
    the assembled model (support vectors, dual coefficients, intercepts) is bit-for-bit the
    model a serial fit produces (``tests/test_models.py`` checks every fitted array). Relies on SVC's private attributes:
    call it only where :func:`svc_fast_path_available`.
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
