"""Small random worlds for the sensor tests (grid and physics): every size, density and wall
count the generator allows on small grids."""

import numpy as np

from gridnav import GridWorld, WorldConfig, generate_world


def random_world(rng, lo=3, hi=13) -> GridWorld:
    """A world of side in [lo, hi), obstacle probability in [0, 0.45), 0-2 walls of 1-5 cells."""
    size = int(rng.integers(lo, hi))
    cfg = WorldConfig(size=size, obstacle_prob=float(rng.uniform(0.0, 0.45)), wall_count=int(rng.integers(0, 3)),
                      wall_min_len=1, wall_max_len=min(size, 5), min_start_goal_distance=1.0)
    return generate_world(cfg, rng)


def free_cells(world) -> np.ndarray:
    """(N, 2) int64 (x, y) of every free cell."""
    ys, xs = np.nonzero(~world.occupancy)
    return np.stack([xs, ys], axis=1).astype(np.int64)
