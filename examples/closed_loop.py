"""Closed loop: train the paper's classifiers, then let them drive in new worlds.

    .venv/bin/python examples/closed_loop.py [--preset paper-10k] [--models rf,xgb,...] [--worlds 1000]

Trains every model on the preset's expert data (dist+dir), scores success and SPL on the grid in
fresh worlds, then retrains the best two on no-corner-cut labels and drives them in the pymunk
world. Prints markdown tables (the numbers in the closed-loop issue come from this script).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import physics  # noqa: F401  (registers the "physics" backend used below)
from gridnav import generate_dataset
from gridnav.app.reports import deviation_table, metrics_table
from gridnav.dagger import fit
from gridnav.dataset import preset
from gridnav.evaluate import EvalConfig, ExpertPolicy, ModelPolicy, evaluate
from gridnav.models import MODEL_NAMES, make_model

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--preset", default="paper-10k")
ap.add_argument("--runs", type=int, help="only this many of the preset's runs")
ap.add_argument("--models", default=",".join(MODEL_NAMES))
ap.add_argument("--worlds", type=int, default=1000)
ap.add_argument("--physics-worlds", type=int, default=500)
ap.add_argument("--seed", type=int, default=0)
args = ap.parse_args()

base = preset(args.preset)
if args.runs:
    base = replace(base, runs=args.runs)
names = args.models.split(",")
grid, phys = {}, {}

df = generate_dataset(base)
summary, _ = evaluate(ExpertPolicy(), base.world, args.worlds, args.seed, EvalConfig())
grid["expert"] = summary
for name in names:
    t0 = time.perf_counter()
    model = fit(lambda: make_model(name, random_state=args.seed), "dist+dir", df)
    summary, _ = evaluate(ModelPolicy(model, "dist+dir", name), base.world, args.worlds, args.seed, EvalConfig())
    grid[name] = summary
    print(f"{name}: grid success {summary['success_rate']:.3f} SPL {summary['spl']:.3f} "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)

best = sorted(names, key=lambda n: -grid[n]["success_rate"])[:2]
ncc = replace(base, world=replace(base.world, diagonal="no-corner-cut"))
df_ncc = generate_dataset(ncc)
ev = EvalConfig(backend="physics")
summary, _ = evaluate(ExpertPolicy(), ncc.world, args.physics_worlds, args.seed, ev)
phys["expert"] = summary
for name in best:
    model = fit(lambda: make_model(name, random_state=args.seed), "dist+dir", df_ncc)
    phys[name], _ = evaluate(ModelPolicy(model, "dist+dir", name), ncc.world, args.physics_worlds, args.seed, ev)
    print(f"{name}: physics success {phys[name]['success_rate']:.3f} SPL {phys[name]['spl']:.3f}", flush=True)

print(f"\n## {args.preset}, dist+dir, grid ({args.worlds} fresh worlds)\n")
print(metrics_table(grid) + "\n\n" + deviation_table(grid))
print(f"\n## {args.preset} (no-corner-cut labels), physics ({args.physics_worlds} fresh worlds)\n")
print(metrics_table(phys) + "\n\n" + deviation_table(phys))
