"""Reinforcement learning beside imitation: PPO on gridnav/GridNav-v0 (0 walls, dist+dir), saved
as safetensors + JSON, reloaded and scored in gridnav.evaluate's closed loop.

    .venv/bin/python examples/rl_baseline.py [--steps N] [--worlds W] [--algo ppo|dqn]

The default --steps (200,000, the `gridnav rl` default) trains in about a minute on one core and
reaches ~0.99 success; tiny budgets (a few thousand steps) only check the wiring.
"""

import argparse
import tempfile

from gridnav.envs.config import GridNavConfig
from gridnav.evaluate import EvalConfig, evaluate
from gridnav.rl import RLPolicy, default_config, train

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--algo", default="ppo")
ap.add_argument("--steps", type=int, default=200_000)
ap.add_argument("--worlds", type=int, default=300, help="evaluation worlds (seed 0's)")
ap.add_argument("--seed", type=int, default=0)
args = ap.parse_args()

config = default_config(args.algo, steps=args.steps, seed=args.seed)
result = train(config)
print(f"{config.algo}: {config.steps:,} steps in {result.wall_time:.1f} s, {len(result.curve.returns):,} episodes")
with tempfile.TemporaryDirectory() as tmp:
    result.save(tmp)
    policy = RLPolicy.load(tmp)  # safetensors + JSON, as `gridnav evaluate --policy DIR` loads it
    world = GridNavConfig(**config.env).world_config
    summary, _ = evaluate(policy, world, worlds=args.worlds, seed=0, config=EvalConfig())
print(f"{policy.name} on {args.worlds} fresh worlds: success {summary['success_rate']:.3f}, "
      f"SPL {summary['spl']:.3f}, collisions {summary['collision_rate']:.3f}, loops {summary['loop_rate']:.3f}")
