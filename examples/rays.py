"""Richer sensors in seconds: the rays of one cell at 8, 16 and 32 rays, then a Random Forest
trained by behaviour cloning at each ray count and scored on the same fresh 3-wall worlds.

Ray j of n points at the bearing j * 360/n degrees clockwise from north (ray j * n/8 is move j);
its reading is d / L - 1/2 (d: distance to the first blocked cell the ray enters or the edge,
L = 1 / max(|sin|, |cos|)), the free-cell count on the 8 lattice rays (gridnav.sensors).

    .venv/bin/python examples/rays.py [--runs 300] [--worlds 200]
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from gridnav import DatasetConfig, WorldConfig, generate_dataset, generate_world, grid_sensors
from gridnav.evaluate import EvalConfig, ModelPolicy, evaluate
from gridnav.features import feature_matrix
from gridnav.models import fit_model, load_model, make_model, save_model
from gridnav.sensors import ray_angles

p = argparse.ArgumentParser()
p.add_argument("--runs", type=int, default=300, help="training worlds (docs/memory-and-maps.md's figures use 10,000)")
p.add_argument("--worlds", type=int, default=200, help="evaluation worlds")
p.add_argument("--walls", type=int, default=3)
args = p.parse_args()

world = generate_world(WorldConfig(wall_count=args.walls), np.random.default_rng(0))
for n in (8, 16, 32):
    r = grid_sensors(world.occupancy, [world.start], n)[0]
    print(f"{n:2d} rays at the start {world.start}: "
          + " ".join(f"{np.degrees(a):.1f}:{v:.2f}" for a, v in zip(ray_angles(n)[:6], r[:6])) + " ...")

config = WorldConfig(wall_count=args.walls)
print(f"\nRandom Forest, {args.runs} training worlds, {args.worlds} evaluation worlds, {args.walls} walls")
print(f"{'rays':>4} success   SPL   collision  loop  success 4+ deviation")
with tempfile.TemporaryDirectory() as tmp:
    for n in (8, 16, 32):
        df = generate_dataset(DatasetConfig(runs=args.runs, world=config, rays=n))
        model = fit_model(make_model("rf", n_estimators=50), feature_matrix(df, "dist+dir"), df["action"].to_numpy())
        folder = save_model(model, Path(tmp) / f"rf-{n}", "dist+dir")  # the manifest records the n sensor columns
        loaded = load_model(folder)
        s, _ = evaluate(ModelPolicy(loaded), config, args.worlds, seed=0, config=EvalConfig(rays=loaded.rays))
        b = s["by_deviation"]["4+"]
        print(f"{n:>4} {s['success_rate']:7.3f} {s['spl']:6.3f} {s['collision_rate']:9.3f} {s['loop_rate']:5.3f}  "
              f"{b['success_rate']:.3f} (n={b['episodes']})")
