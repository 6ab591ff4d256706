"""Scale-out on Ray against the local process pool: paper-10k and one Table 3 column (one model on
its four datasets, the paper's row split), with 1 and 2 Ray workers, in the same run.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_ray.py [--model nb] [--repeats 3]

Start-up is stated apart: ``ray.init`` (a local instance with N CPUs) and the first call through
it (worker processes start, import gridnav, load numba's cache) are not in the steady-state
figures. Every result through Ray is checked equal to the local pool's. Prints the machine's
load average at start and end: on a shared box the figures move with it.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace

import pandas as pd

from gridnav.dataset import generate_dataset, preset
from gridnav.experiments.reproduce import run_table3

TIMING = ("fit_seconds", "predict_seconds", "fit_cpu_seconds", "predict_cpu_seconds")


def best(fn, repeats):
    """(best seconds of ``repeats`` calls, last result)."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def strip(result):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in result["records"]]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="nb", help="the Table 3 model (row) to train on its four datasets")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    import ray

    from gridnav.parallel.ray_executor import RayExecutor

    print(f"CPUs {os.cpu_count()}, load average at start {[round(v, 2) for v in os.getloadavg()]}")
    config = preset("paper-10k")
    data_dir = tempfile.mkdtemp(prefix="bench-ray-")
    t3 = dict(models=(args.model,), splits=("row",), sensitivity=False)
    generate_dataset(replace(config, runs=200))  # numba compiled (or its cache loaded) here first
    run_table3(data_dir, workers=1, **t3)  # the three datasets cached in data_dir for every run below

    rows = []
    ref_df = None
    ref_t3 = None
    for workers in (1, 2):
        t, df = best(lambda: generate_dataset(replace(config, workers=workers)), args.repeats)
        ref_df = df if ref_df is None else ref_df
        pd.testing.assert_frame_equal(df, ref_df)
        tt, res = best(lambda: run_table3(data_dir, workers=workers, **t3), args.repeats)
        ref_t3 = strip(res) if ref_t3 is None else ref_t3
        assert strip(res) == ref_t3
        rows.append((f"local pool, {workers} worker{'s' * (workers > 1)}", "-", "-", t, tt))
    for n in (1, 2):
        t0 = time.perf_counter()
        ray.init(num_cpus=n, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
        init = time.perf_counter() - t0
        ex = RayExecutor("local")  # joins the instance above
        t0 = time.perf_counter()
        first = generate_dataset(config, executor=ex)
        first_call = time.perf_counter() - t0
        pd.testing.assert_frame_equal(first, ref_df)
        t, df = best(lambda: generate_dataset(config, executor=ex), args.repeats)
        pd.testing.assert_frame_equal(df, ref_df)
        tt, res = best(lambda: run_table3(data_dir, executor=ex, **t3), args.repeats)
        assert strip(res) == ref_t3
        ray.shutdown()
        rows.append((f"Ray, {n} worker{'s' * (n > 1)}", f"{init:.2f}", f"{first_call:.2f}", t, tt))

    print(f"paper-10k: {config.runs} runs, {len(ref_df):,} rows; Table 3 column: {args.model} on "
          f"{len(ref_t3)} datasets (row split); best of {args.repeats}; every result equal to the local pool's\n")
    print("| executor | ray.init s | first paper-10k call s (workers start) | paper-10k s | "
          f"Table 3 {args.model} column s |")
    print("| --- | --- | --- | --- | --- |")
    for name, init, first_call, t, tt in rows:
        print(f"| {name} | {init} | {first_call} | {t:.2f} | {tt:.2f} |")
    print(f"\nload average at end {[round(v, 2) for v in os.getloadavg()]}")


if __name__ == "__main__":
    main()
