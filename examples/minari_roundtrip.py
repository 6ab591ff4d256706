"""Expert episodes of gridnav/GridNav-v0 as a Minari dataset, read back with Minari, turned into
gridnav's dataset table, and a Random Forest cloned from it and scored in closed loop.

    python examples/minari_roundtrip.py --episodes 200 --worlds 200 --out runs/minari

Headless, seconds with the defaults. The dataset goes to OUT/gridnav/GridNav-expert-v0 (the
datasets folder Minari reads with MINARI_DATASETS_PATH=OUT).
"""

from __future__ import annotations

import argparse
import os

import gymnasium as gym
import minari

from gridnav.dagger import fit
from gridnav.evaluate import ExpertPolicy, ModelPolicy, evaluate
from gridnav.minari_data import export, load, to_table
from gridnav.models import make_model
from gridnav.world import WorldConfig

NAME = "gridnav/GridNav-expert-v0"

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--episodes", type=int, default=200, help="expert episodes to record (default 200)")
ap.add_argument("--worlds", type=int, default=200, help="closed-loop evaluation worlds (default 200)")
ap.add_argument("--walls", type=int, default=1, help="walls per world (default 1)")
ap.add_argument("--out", default="runs/minari", help="the Minari datasets folder (default runs/minari)")
args = ap.parse_args()

env = gym.make("gridnav/GridNav-v0", walls=args.walls)
folder, steps = export(NAME, env, ExpertPolicy(), args.episodes, seed=0, root=args.out, replace=True)
print(f"{args.episodes} episodes, {steps} steps -> {folder}")

os.environ["MINARI_DATASETS_PATH"] = args.out  # where minari.load_dataset looks
dataset = minari.load_dataset(NAME)
first = next(dataset.iterate_episodes())
table = to_table(load(NAME))  # gridnav's dataset columns, one row per step
print(f"{dataset.total_episodes} episodes read back; episode 0: {len(first)} steps, observations "
      f"{first.observations.shape}, moves {first.actions.tolist()}, info keys {sorted(first.infos)}; "
      f"table {len(table):,} rows")
recovered = dataset.recover_environment()
obs, _ = recovered.reset(seed=0)
print(f"recovered {recovered.spec.id} with {recovered.spec.kwargs}: first observation "
      f"{[round(float(v), 2) for v in obs]}")

model = fit(lambda: make_model("rf", n_estimators=50), "dist+dir", table)
summary, _ = evaluate(ModelPolicy(model, "dist+dir"), WorldConfig(wall_count=args.walls), args.worlds, seed=0)
lo, hi = summary["success_rate_ci"]
print(f"closed-loop success of the cloned RF: {summary['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] "
      f"on {args.worlds} new worlds")
