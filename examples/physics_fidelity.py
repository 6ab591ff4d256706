"""Grid vs physics in one short, headless script.

1. Draw a world as ASCII and build its pymunk twin (a PhysicsWorld).
2. Compare the 8 grid sensors with the physics sensors at the start cell.
3. Replay the A* expert of both diagonal rules through the physics world.
4. Write a small fidelity report over a few generated runs.

Run it from the repository root:

    .venv/bin/python examples/physics_fidelity.py --runs 20 --out out/physics-fidelity

(``GRIDNAV_EXAMPLE_RUNS`` and ``GRIDNAV_EXAMPLE_OUT`` in the environment work too.)
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import physics
from gridnav.experiments import fidelity
from gridnav import DatasetConfig, GridWorld, grid_sensors
from gridnav.directions import NAMES

# North is at the top. The free expert squeezes diagonally past blocked corners; a round robot
# cannot, so it collides where the no-corner-cut expert walks around.
MAP = """
.......G
..#.....
.#..##..
......#.
..#.....
S...#...
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=int(os.environ.get("GRIDNAV_EXAMPLE_RUNS", 20)))
    parser.add_argument("--out", type=Path, default=Path(os.environ.get("GRIDNAV_EXAMPLE_OUT", "out/physics-fidelity")))
    args = parser.parse_args()

    world = GridWorld.from_ascii(MAP)
    pw = physics.PhysicsWorld(world)  # default PhysicsConfig: a dynamic disc of radius 0.3, line rays, no sensor or actuation noise
    print(world.render())

    grid = grid_sensors(world.occupancy, [world.start])[0]
    phys = pw.read_sensors()[0]  # at the agent's centre, in the grid's unit (free cells)
    rays = pw.sensor_rays()  # the same rays with metric distances and hit points
    print("\nsensor   grid  physics  distance (cells)")
    for i, name in enumerate(NAMES):
        note = "  <- the ray touches a blocked corner first" if phys[i] != grid[i] else ""
        print(f"{name:>6} {grid[i]:6d} {phys[i]:8.2f} {rays.distances[0, i]:9.3f}{note}")

    print()
    for rule in ("free", "no-corner-cut"):
        rep = physics.expert_replay(pw, rule)
        if rep.completed:
            print(f"{rule:>13} expert: all {len(rep.outcomes)} moves arrived, {rep.sim_time:.2f} simulated s")
        else:
            bad = rep.outcomes[rep.failed_move]
            cell = rep.path[rep.failed_move]
            print(f"{rule:>13} expert: move {rep.failed_move} from {cell} ended in {bad.status} "
                  f"at ({bad.contact[0]:.2f}, {bad.contact[1]:.2f}); the agent is back on {pw.cell}")

    config = fidelity.FidelityConfig(samples_per_move=1, seed=0)
    summary, paths = fidelity.fidelity_report(DatasetConfig(runs=args.runs), args.out, config,
                                             source_label=f"{args.runs} generated runs")
    print(f"\nfidelity over {summary['runs']} runs ({summary['states']} labelled states):")
    print(f"  exact agreement at cell centres: axis {summary['axis_agreement']:.1%}, "
          f"diagonal {summary['diagonal_agreement']:.1%}")
    print(f"  expert completion in physics: free {summary['expert_completion']['free']:.1%}, "
          f"no-corner-cut {summary['expert_completion']['no-corner-cut']:.1%}")
    print(f"  report: {paths[0]}")


if __name__ == "__main__":
    main()
