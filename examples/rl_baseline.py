"""Reinforcement learning beside imitation: PPO on gridnav/GridNav-v0 (0 walls, dist+dir), saved
as safetensors + JSON, reloaded and scored in gridnav.evaluate's closed loop; or SAC on the
continuous physics env, scored by the same closed loop on the physics backend (its velocity
commands driven by the backend's own loop, physics.continuous).

    .venv/bin/python examples/rl_baseline.py [--steps N] [--worlds W] [--algo ppo|dqn|sac]
    .venv/bin/python examples/rl_baseline.py --algo ppo --env gridnav/PhysicsNav-v0 --steps 40000
    .venv/bin/python examples/rl_baseline.py --algo sac --steps 100000 --worlds 200 --eval-seed 7 \
        --env-kwargs '{"features": "dist+dir", "walls": 0, "rays": 8}'   # an observation variant

The default --steps (200,000, the `gridnav rl` default) trains PPO in about a minute on one core
and reaches ~0.99 success; tiny budgets (a few thousand steps) only check the wiring. A policy
of the 8 moves trained on gridnav/PhysicsNav-v0 is scored on the physics backend.
"""

import argparse
import json
import tempfile

from gridnav.envs.config import GridNavConfig, split_env_kwargs
from gridnav.evaluate import EvalConfig, evaluate
from gridnav.rl import RLPolicy, default_config, train

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--algo", default="ppo")
ap.add_argument("--env", help="Gymnasium ID (default: the algorithm's, see gridnav.rl.default_config)")
ap.add_argument("--steps", type=int, default=None, help="training env steps (default: the algorithm's)")
ap.add_argument("--worlds", type=int, default=300, help="evaluation worlds")
ap.add_argument("--eval-seed", type=int, default=0, help="evaluation worlds' seed (0: the tables'; 7: validation)")
ap.add_argument("--seed", type=int, default=0)
ap.add_argument("--env-kwargs", type=json.loads, help="the env's keyword arguments as JSON (replacing the default's)")
args = ap.parse_args()

overrides = {"seed": args.seed}
if args.env_kwargs is not None:
    overrides["env"] = args.env_kwargs
if args.env:
    overrides["env_id"] = args.env
if args.steps:
    overrides["steps"] = args.steps
config = default_config(args.algo, **overrides)
result = train(config)
print(f"{config.algo}: {config.steps:,} steps in {result.wall_time:.1f} s, {len(result.curve.returns):,} episodes")
with tempfile.TemporaryDirectory() as tmp:
    result.save(tmp)
    policy = RLPolicy.load(tmp)  # safetensors + JSON, as `gridnav evaluate --policy DIR` loads it
    backend = "grid" if config.env_id == "gridnav/GridNav-v0" else "physics"
    grid_kw = split_env_kwargs(config.env)[0]
    if backend == "physics":
        import physics  # noqa: F401  (registers the "physics" evaluation backend)

        grid_kw.setdefault("diagonal", "no-corner-cut")
    world = GridNavConfig(**grid_kw).world_config
    summary, _ = evaluate(policy, world, worlds=args.worlds, seed=args.eval_seed, config=EvalConfig(backend=backend))
    name = policy.name
print(f"{name} ({backend}, {config.env}) on {args.worlds} fresh worlds of seed {args.eval_seed}: success "
      f"{summary['success_rate']:.3f}, SPL {summary['spl']:.3f}, collisions {summary['collision_rate']:.3f}, "
      f"time-outs {summary['timeout_rate']:.3f}")
