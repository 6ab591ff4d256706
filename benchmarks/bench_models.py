"""Fit and predict times of the seven classifiers on the paper's datasets (80/20 row split), and
the gain of gridnav's exact SVM prediction over plain scikit-learn.

    python benchmarks/bench_models.py                         # all models, paper-10k + paper-10k-3walls
    python benchmarks/bench_models.py --svc-gain --jobs 2     # the SVM path vs plain SVC, Dist+Dir_10k
    python benchmarks/bench_models.py --presets paper-3k --runs 500 --models rf,nb   # quick

Prints wall and CPU seconds per fit and per prediction of the test rows. CPU seconds do not grow
when other work shares the machine; wall seconds do, so compare wall times only on an idle
machine. ``--svc-gain`` times, on one preset (default paper-10k with feature set dist+dir, the
paper's Dist+Dir_10k column), a plain ``sklearn.svm.SVC`` with the same parameters as
``make_model("svm")`` (fit, then libsvm's ``predict``) against gridnav's ``fit_model`` (a plain fit
since the parallel one-vs-one fit was dropped) and ``predict_model`` (decision values by matrix
products in ``--jobs`` BLAS threads), and prints both times, the ratios, whether the fitted
arrays are identical and how many labels differ.
Datasets are cached in ``--data-dir`` (default data/).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from gridnav.experiments.reproduce import cached_dataset
from gridnav.experiments.training import split_indices
from gridnav.features import feature_matrix
from gridnav.models import MODEL_NAMES, final_estimator, fit_model, make_model, predict_model
from gridnav.models.svc import svc_fast_path_available


def timed(fn):
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def svc_gain(X, y, tr, te, jobs: int) -> None:
    """Plain SVC against gridnav's SVM path on the same rows; prints times and ratios."""
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    ours = make_model("svm", random_state=42)
    params = final_estimator(ours).get_params()
    plain = Pipeline([("scaler", StandardScaler()), ("svm", SVC(**params))])
    print(f"svc gain: {len(tr)} training rows, {len(te)} test rows, {X.shape[1]} features, SVC({params['kernel']}, "
          f"C={params['C']}, gamma={params['gamma']!r}), {jobs} threads for gridnav; "
          f"fast path available for this scikit-learn: {svc_fast_path_available()}", flush=True)
    _, pf_w, pf_c = timed(lambda: plain.fit(X[tr], y[tr]))
    ref, pp_w, pp_c = timed(lambda: plain.predict(X[te]))
    print(f"  plain SVC      fit {pf_w:7.1f} s wall ({pf_c:7.1f} s cpu)   predict {pp_w:6.1f} s wall ({pp_c:6.1f} s cpu)",
          flush=True)
    _, of_w, of_c = timed(lambda: fit_model(ours, X[tr], y[tr], n_jobs=jobs))
    pred, op_w, op_c = timed(lambda: predict_model(ours, X[te], n_jobs=jobs))
    print(f"  gridnav        fit {of_w:7.1f} s wall ({of_c:7.1f} s cpu)   predict {op_w:6.1f} s wall ({op_c:6.1f} s cpu)")
    a, b = final_estimator(plain), final_estimator(ours)
    same = all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("support_", "dual_coef_", "intercept_", "n_support_"))
    print(f"  speed-up       fit x{pf_w / of_w:.2f} wall   predict x{pp_w / op_w:.2f} wall   "
          f"fit + predict x{(pf_w + pp_w) / (of_w + op_w):.2f} wall")
    print(f"  identical fitted model: {same}; labels differing from libsvm's predict: {int(np.sum(ref != pred))} "
          f"of {len(ref)}; n_support {int(a.n_support_.sum())}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", default="paper-10k,paper-10k-3walls")
    p.add_argument("--models", default=",".join(MODEL_NAMES))
    p.add_argument("--features", default="dist+dir")
    p.add_argument("--runs", type=int, help="shrink each preset to this many runs")
    p.add_argument("--jobs", type=int, default=1, help="threads per model (default 1)")
    p.add_argument("--data-dir", default="data")
    p.add_argument("--svc-gain", action="store_true",
                   help="only the SVM: plain SVC vs gridnav's speed-ups, on the first preset of --presets "
                        "(default paper-10k)")
    args = p.parse_args()
    print(f"cpus {len(os.sched_getaffinity(0))}, load average {os.getloadavg()}, jobs {args.jobs}")
    if args.svc_gain:
        preset = args.presets.split(",")[0]
        df, _ = cached_dataset(preset, args.data_dir, args.runs)
        X = feature_matrix(df, args.features)
        y = df["action"].to_numpy()
        tr, te = split_indices(df, "row", 0.2, 42)
        print(f"preset {preset}, features {args.features}, 80/20 row split (seed 42)")
        svc_gain(X, y, tr, te, args.jobs)
        print(f"load average at end {os.getloadavg()}")
        return
    print(f"{'preset':<18} {'model':<7} {'n_train':>8} {'fit wall':>9} {'fit cpu':>8} {'pred wall':>9} "
          f"{'pred cpu':>8} {'accuracy':>8}")
    for preset in args.presets.split(","):
        df, _ = cached_dataset(preset, args.data_dir, args.runs)
        X = feature_matrix(df, args.features)
        y = df["action"].to_numpy()
        tr, te = split_indices(df, "row", 0.2, 42)
        for name in args.models.split(","):
            model = make_model(name, random_state=42, n_jobs=args.jobs)
            _, fw, fc = timed(lambda: fit_model(model, X[tr], y[tr], n_jobs=args.jobs))
            pred, pw, pc = timed(lambda: predict_model(model, X[te], n_jobs=args.jobs))
            print(f"{preset:<18} {name:<7} {len(tr):>8} {fw:>8.1f}s {fc:>7.1f}s {pw:>8.1f}s {pc:>7.1f}s "
                  f"{np.mean(pred == y[te]):>8.4f}", flush=True)


if __name__ == "__main__":
    main()
