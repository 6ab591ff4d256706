"""Closed-loop evaluation speed: lockstep (one batched predict per step) against one episode at a
time with one predict per step, timed in the same run; plus physics episodes.

    .venv/bin/python benchmarks/bench_evaluate.py [--episodes 1000] [--reference 50] [--physics 200]
"""

from __future__ import annotations

import argparse
import sys
import time

import physics  # registers the "physics" backend
from gridnav import DatasetConfig, WorldConfig, generate_dataset
from gridnav.dagger import fit
from gridnav.evaluate import EvalConfig, ExpertPolicy, ModelPolicy, eval_worlds, run_episodes
from gridnav.models import make_model


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--reference", type=int, default=50, help="episodes run one at a time")
    ap.add_argument("--physics", type=int, default=200, help="physics episodes (0 skips)")
    ap.add_argument("--train-runs", type=int, default=10000)
    args = ap.parse_args()

    df = generate_dataset(DatasetConfig(runs=args.train_runs))
    t0 = time.perf_counter()
    rf = fit(lambda: make_model("rf", random_state=0), "dist+dir", df)
    print(f"Random Forest (100 trees) fitted on {len(df)} rows in {time.perf_counter() - t0:.1f} s")
    policy = ModelPolicy(rf, "dist+dir", "rf")
    worlds = eval_worlds(WorldConfig(), args.episodes, seed=0)
    run_episodes(policy, worlds[:5])  # warm

    t0 = time.perf_counter()
    eps = run_episodes(policy, worlds)
    t_lock = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = run_episodes(policy, worlds[:args.reference], lockstep=False)
    t_ref = time.perf_counter() - t0
    assert [e.actions for e in ref] == [e.actions for e in eps[:args.reference]], "lockstep changed episodes"
    per_lock, per_ref = t_lock / len(eps), t_ref / len(ref)
    steps = sum(e.steps for e in eps)
    print(f"lockstep     : {len(eps)} RF episodes ({steps} steps) in {t_lock:.2f} s  ({per_lock * 1e3:.2f} ms/episode)")
    print(f"one at a time: {len(ref)} RF episodes in {t_ref:.2f} s  ({per_ref * 1e3:.1f} ms/episode)")
    print(f"speed-up     : {per_ref / per_lock:.0f}x")

    if args.physics:
        pw = eval_worlds(WorldConfig(diagonal="no-corner-cut"), args.physics, seed=1)
        for name, pol in (("expert", ExpertPolicy()), ("rf", policy)):
            t0 = time.perf_counter()
            pe = run_episodes(pol, pw, EvalConfig(backend="physics"))
            dt = time.perf_counter() - t0
            print(f"physics      : {len(pe)} {name} episodes in {dt:.2f} s ({len(pe) / dt:.0f} episodes/s, "
                  f"{sum(e.steps for e in pe) / dt:.0f} moves/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
