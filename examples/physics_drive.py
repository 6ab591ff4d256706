"""Drive the dynamic agent with a continuous velocity command and watch it slide along a wall.

The agent starts below a long wall and is pushed north-east, half into the wall: pymunk's
solver stops the northward part at the wall's face and the eastward part carries it along.
The script prints where it went, its velocity and the contacts pymunk reported.

Run it from the repository root (headless, a second or two):

    .venv/bin/python examples/physics_drive.py --seconds 2
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import physics
from gridnav import GridWorld

# North is at the top: a wall on row y = 2 (its south face at y = 2), the agent starts at S (1, 0).
MAP = """
..........
..........
.########.
..........
.S.......G
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated seconds of pushing")
    args = parser.parse_args()

    world = GridWorld.from_ascii(MAP)
    pw = physics.PhysicsWorld(world)  # default PhysicsConfig: no noise, so the run is exact
    cfg = pw.config
    x0, y0 = pw.position
    wall = 2.0  # the wall's bottom face (row y = 2 of the grid, counted from the south)
    print(f"start ({x0:.3f}, {y0:.3f}); the wall's face is at y = {wall:g}, the agent's radius {cfg.agent_radius:g}")
    v = cfg.max_speed / math.sqrt(2)
    contacts = []  # contacts begun (one that keeps touching is one contact, its impulse summed)
    for _ in range(round(args.seconds / 0.25)):  # one command every quarter of a simulated second
        r = pw.drive((v, v), 0.25)
        contacts += r.contacts
    x, y = r.position
    print(f"after {args.seconds:g} s of pushing north-east at {cfg.max_speed:g} cells/s: "
          f"({x:.3f}, {y:.3f}), velocity ({r.velocity[0]:.2f}, {r.velocity[1]:.2f}) cells/s")
    print(f"slid {x - x0:.3f} cells east along the wall; gap to the face {wall - y - cfg.agent_radius:+.4f} "
          f"(overlap never beyond the slop {cfg.slop:g})")
    print(f"contacts reported by pymunk: {len(contacts)}"
          + (f", the first at ({contacts[0].point[0]:.2f}, {contacts[0].point[1]:.2f}), "
             f"impulse {sum(c.impulse for c in contacts):.3f} in all" if contacts else ""))
    print(f"sensors now (N NE E SE S SW W NW): {' '.join(f'{d:.2f}' for d in np.ravel(pw.read_sensors()))}")


if __name__ == "__main__":
    main()
