"""The paper's scikit-learn MLP (Table 4's protocol, no early stopping) with and without
flushing subnormal floats to zero (gridnav.experiments.training.flush_denormals), in one run:

    .venv/bin/python benchmarks/bench_paper_mlp.py [--layers 256-128-64] [--epochs 100] [--data-dir data]

Trains the same net on paper-10k-3walls' row split (seed 42) for ``--epochs`` epochs twice, one
BLAS thread, and prints for each the CPU seconds per epoch (first and last tenth of the epochs,
and overall), the subnormal values left in the weights and Adam's first moments, whether the
two trained nets are bit-identical once the plain net's subnormal weights are read as 0, how
many weights differ and by how much, and how often they predict the same move on the test rows. CPU time of this process is measured, so other load on the
machine inflates it less than wall time; the load average is printed beside.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from gridnav.experiments.jobs import _split, cached_dataset  # noqa: E402
from gridnav.experiments.paper import TABLE4_COLUMN  # noqa: E402
from gridnav.experiments.training import flush_denormals, paper_mlp  # noqa: E402
from gridnav.features import feature_matrix  # noqa: E402


def subnormals(arrays) -> int:
    tiny = np.finfo(np.float64).tiny
    return int(sum(np.count_nonzero((a != 0) & (np.abs(a) < tiny)) for a in arrays))


def train(X, y, layers, epochs, flush: bool) -> dict:
    """Fit the paper's MLP, timing every epoch (CPU time) through its loss curve's growth."""
    from sklearn.exceptions import ConvergenceWarning

    model = paper_mlp(layers, seed=42, max_iter=epochs)
    mlp = model.steps[-1][1]
    mlp.set_params(tol=0.0, n_iter_no_change=epochs + 1)  # run every epoch: a fixed amount of work
    stamps = []
    real_update = type(mlp)._update_no_improvement_count

    def stamped(self, *args, **kwargs):  # called once per epoch, after its last batch
        stamps.append(time.process_time())
        return real_update(self, *args, **kwargs)

    type(mlp)._update_no_improvement_count = stamped
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            start = time.process_time()
            if flush:
                with flush_denormals():
                    model.fit(X, y)
            else:
                model.fit(X, y)
    finally:
        type(mlp)._update_no_improvement_count = real_update
    per_epoch = np.diff([start] + stamps)
    tenth = max(1, len(per_epoch) // 10)
    return {"model": mlp, "scaler": model.steps[0][1], "epochs": len(per_epoch), "total": float(per_epoch.sum()),
            "first": float(per_epoch[:tenth].mean()), "last": float(per_epoch[-tenth:].mean()),
            "subnormal_weights": subnormals(mlp.coefs_ + mlp.intercepts_),
            "subnormal_moments": subnormals(mlp._optimizer.ms)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layers", default="256-128-64")
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--data-dir", default="data")
    args = ap.parse_args()
    layers = tuple(int(v) for v in args.layers.split("-"))
    table, path = cached_dataset(TABLE4_COLUMN.preset, args.data_dir, None)
    tr, te = _split(str(path), "row", 42)
    X = feature_matrix(table, TABLE4_COLUMN.features)[tr]
    y = np.asarray(table["action"], dtype=np.int64)[tr]
    print(f"paper MLP {list(layers)}, {args.epochs} epochs on {len(tr):,} rows of {path.name}, one BLAS thread; "
          f"load {os.getloadavg()[0]:.2f}")
    with flush_denormals():  # imports torch now, not inside the timed fit
        pass
    runs = {}
    for flush in (False, True):
        r = runs[flush] = train(X, y, layers, args.epochs, flush)
        print(f"{'flush subnormals' if flush else 'plain':>16}: {r['total']:7.1f} CPU s, {r['total'] / r['epochs']:.2f} s/epoch "
              f"(first tenth {r['first']:.2f}, last tenth {r['last']:.2f}); subnormals left: "
              f"{r['subnormal_weights']} weights, {r['subnormal_moments']} Adam moments")
    a, b = runs[False]["model"], runs[True]["model"]
    tiny = np.finfo(np.float64).tiny
    pairs = list(zip(a.coefs_ + a.intercepts_, b.coefs_ + b.intercepts_))
    same = all(np.array_equal(np.where(np.abs(p) < tiny, 0.0, p), q) for p, q in pairs)
    differ = sum(int(np.count_nonzero(np.where(np.abs(p) < tiny, 0.0, p) != q)) for p, q in pairs)
    largest = max(float(np.max(np.abs(p - q))) for p, q in pairs)
    scale = max(float(np.max(np.abs(p))) for p, _ in pairs)
    Xt = runs[False]["scaler"].transform(feature_matrix(table, TABLE4_COLUMN.features)[te])
    agree = float(np.mean(a.predict(Xt) == b.predict(Xt)))
    print(f"speed-up {runs[False]['total'] / runs[True]['total']:.2f}x (last tenth {runs[False]['last'] / runs[True]['last']:.2f}x); "
          f"nets bit-identical once the plain net's subnormals read as 0: {same} ({differ} of "
          f"{sum(p.size for p, _ in pairs):,} weights differ, by at most {largest:.1e}; largest weight {scale:.2f}); "
          f"the same prediction on "
          f"{agree:.2%} of the {len(te):,} test rows; final loss {a.loss_:.12f} / {b.loss_:.12f}; load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
