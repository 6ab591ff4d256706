"""A real benchmark map in seconds: the MovingAI arena map (49 x 49) and its scenarios, the
full-map A* expert and `mapping` (A* on the robot's own ray map) on the first few scenarios on
the grid, and the expert in physics (pymunk, a disc of radius 0.3 cells) on the first two.

    .venv/bin/python examples/real_maps.py [--grid 20] [--physics 2]
"""

import argparse
import time
from pathlib import Path

import physics  # noqa: F401  (registers the physics backend)
from gridnav.evaluate import EvalConfig, ExpertPolicy, run_episodes, summarize
from gridnav.maps import load_map, load_scenarios
from gridnav.policies import MappingPolicy
from gridnav.world import GridWorld

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "movingai"

p = argparse.ArgumentParser()
p.add_argument("--grid", type=int, default=20, help="scenarios run on the grid (from the first)")
p.add_argument("--physics", type=int, default=2, help="scenarios run in physics (from the first)")
args = p.parse_args()

gmap = load_map(DATA / "arena.map")
scens = load_scenarios(DATA / "arena.map.scen")
print(f"{gmap.path.name}: {gmap.width} x {gmap.height} cells, {int(gmap.occupancy.sum())} blocked; "
      f"{len(scens)} scenarios")


def worlds(n):
    return [GridWorld(gmap.occupancy, s.start, s.goal) for s in scens[:n]]


rule = "no-corner-cut"  # the benchmarks' rule (and the one a disc can follow)
runs = [("expert", "grid", ExpertPolicy(), args.grid), ("mapping", "grid", MappingPolicy(), args.grid),
        ("expert", "physics", ExpertPolicy(), args.physics)]
print(f"{'policy':<8} {'backend':<8} {'n':>3} {'success':>8} {'SPL':>6} {'collision':>9} {'ref. match':>10} {'s':>6}")
for name, backend, policy, n in runs:
    t0 = time.perf_counter()
    eps = run_episodes(policy, worlds(n), EvalConfig(backend=backend, diagonal=rule))
    s = summarize(eps, n_boot=200)
    match = sum(abs(e.optimal_cost - sc.length) <= 1e-4 for e, sc in zip(eps, scens))
    print(f"{name:<8} {backend:<8} {n:>3} {s['success_rate']:8.3f} {s['spl']:6.3f} {s['collision_rate']:9.3f} "
          f"{match:>6}/{n:<3} {time.perf_counter() - t0:6.2f}")
