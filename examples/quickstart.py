"""Quick start: a random world, its A* path, the sensors along it, and a small dataset.

    .venv/bin/python examples/quickstart.py [RUNS]
"""

import argparse

import numpy as np

import gridnav

p = argparse.ArgumentParser(description="A random world, its A* path, its sensors, and a small dataset.")
p.add_argument("runs", nargs="?", type=int, default=500, help="runs of the dataset (default 500)")
runs = p.parse_args().runs

world = gridnav.generate_world(gridnav.WorldConfig(wall_count=2), np.random.default_rng(7))
path = gridnav.astar(world.occupancy, world.start, world.goal)
print(world.render(path))
print("sensors (N NE E SE S SW W NW) at the start:", gridnav.grid_sensors(world.occupancy, [world.start])[0])

df = gridnav.generate_dataset(gridnav.DatasetConfig(runs=runs, seed=1))
print(f"{runs} runs -> {len(df)} labelled steps ({len(df) / runs:.2f} per run)")
print(df.head())
