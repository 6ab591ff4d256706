"""Memory, maps and classical local planners, in seconds: bug2 and mapping (A* on the robot's
own ray map) against the full-map A* expert, then a GRU and a map-feature MLP trained by
behaviour cloning + DAgger with the mapping expert's labels, all on fresh 3-wall worlds.

    .venv/bin/python examples/memory_and_maps.py [--runs 60] [--worlds 60] [--iterations 1]
"""

import argparse

from gridnav.dagger import DaggerConfig, dagger
from gridnav.dataset import DatasetConfig
from gridnav.evaluate import EvalConfig, ExpertPolicy, evaluate
from gridnav.models import make_model
from gridnav.models.gru import GRUConfig
from gridnav.policies import Bug2Policy, MappingPolicy
from gridnav.policies.imitation import ClassifierLearner, GRULearner
from gridnav.world import GridWorld, WorldConfig

p = argparse.ArgumentParser()
p.add_argument("--runs", type=int, default=60, help="training worlds")
p.add_argument("--worlds", type=int, default=60, help="evaluation worlds")
p.add_argument("--iterations", type=int, default=1, help="DAgger iterations after behaviour cloning")
p.add_argument("--walls", type=int, default=3)
args = p.parse_args()

trap = GridWorld.from_ascii("""
..............
......G.......
..............
..#########...
..#.......#...
..#...S...#...
..#.......#...
..............
""")
from gridnav.evaluate import run_episodes  # noqa: E402

for policy in (MappingPolicy(), Bug2Policy()):
    ep = run_episodes(policy, [trap], EvalConfig())[0]
    print(f"{policy.name} in a U-shaped trap: {ep.outcome} in {ep.steps} moves (optimum {ep.optimal_moves})")
    print(trap.render(ep.cells), end="\n\n")

world = WorldConfig(wall_count=args.walls)
rows = {}
for policy in (ExpertPolicy(), MappingPolicy(), Bug2Policy()):
    rows[policy.name], _ = evaluate(policy, world, args.worlds, seed=1)
config = DaggerConfig(train=DatasetConfig(runs=args.runs, world=world), iterations=args.iterations,
                      eval_worlds=args.worlds, seed=1)
for name, learner in (("gru", GRULearner(GRUConfig(hidden=32, epochs=3), refit_epochs=2, expert="mapping")),
                      ("egomap mlp", ClassifierLearner(lambda: make_model("mlp", max_epochs=10), "egomap", "mapping"))):
    its = dagger(learner, config)
    rows[f"{name} BC"], rows[f"{name} DAgger"] = its[0].summary, its[-1].summary

print(f"{'policy':<16} success   SPL   collision  success 4+ deviation")
for name, s in rows.items():
    print(f"{name:<16} {s['success_rate']:7.3f} {s['spl']:6.3f} {s['collision_rate']:9.3f}  "
          f"{s['by_deviation']['4+']['success_rate']:.3f} (n={s['by_deviation']['4+']['episodes']})")
