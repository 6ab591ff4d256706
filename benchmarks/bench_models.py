"""Fit and predict times of the seven classifiers on the paper's datasets (80/20 row split).

    python benchmarks/bench_models.py                         # all models, paper-10k + paper-10k-3walls
    python benchmarks/bench_models.py --models svm --svm-variants
    python benchmarks/bench_models.py --presets paper-3k --runs 500 --models rf,nb   # quick

Prints wall and CPU seconds per fit and per prediction of the test rows. CPU seconds do not grow
when other work shares the machine; wall seconds do, so compare wall times only on an idle
machine. ``--svm-variants`` also times the exact SVM speed-ups against plain scikit-learn:
libsvm's ``predict`` vs the matrix-product prediction (labels compared row by row), and a
serial ``fit`` vs one-vs-one pairs in ``--jobs`` threads (fitted arrays compared bit for bit).
Datasets are cached in ``--data-dir`` (default data/).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from gridnav.experiments.training import split_indices
from gridnav.features import feature_matrix
from gridnav.models import MODEL_NAMES, final_estimator, fit_model, make_model, predict_model
from gridnav.experiments.reproduce import cached_dataset


def timed(fn):
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", default="paper-10k,paper-10k-3walls")
    p.add_argument("--models", default=",".join(MODEL_NAMES))
    p.add_argument("--features", default="dist+dir")
    p.add_argument("--runs", type=int, help="shrink each preset to this many runs")
    p.add_argument("--jobs", type=int, default=1, help="threads per model (default 1)")
    p.add_argument("--data-dir", default="data")
    p.add_argument("--svm-variants", action="store_true")
    args = p.parse_args()
    print(f"cpus {len(os.sched_getaffinity(0))}, load average {os.getloadavg()}, jobs {args.jobs}")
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
            if name == "svm" and args.svm_variants:
                ref, lw, lc = timed(lambda: model.predict(X[te]))
                print(f"{'':<18} svm: libsvm predict {lw:.1f}s wall / {lc:.1f}s cpu; matrix-product predict "
                      f"{pw:.1f}s / {pc:.1f}s; labels differing: {int(np.sum(ref != pred))} of {len(ref)}")
                if args.jobs > 1:
                    serial = make_model("svm", random_state=42)
                    _, sw, sc = timed(lambda: serial.fit(X[tr], y[tr]))
                    a, b = final_estimator(serial), final_estimator(model)
                    same = all(np.array_equal(getattr(a, k), getattr(b, k))
                               for k in ("support_", "dual_coef_", "intercept_", "_n_support"))
                    print(f"{'':<18} svm: serial fit {sw:.1f}s wall / {sc:.1f}s cpu; pairs in {args.jobs} threads "
                          f"{fw:.1f}s / {fc:.1f}s; identical model: {same}")


if __name__ == "__main__":
    main()
