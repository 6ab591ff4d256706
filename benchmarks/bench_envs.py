"""Env-steps per second of gridnav/GridNav-v0: the native vector env against Gymnasium's
``vectorization_mode="sync"`` over the same number of envs, in one run, one process (one core);
then the same for the physics envs (gridnav/PhysicsNav-v0, gridnav/PhysicsNavContinuous-v0),
whose vector env steps all its worlds' pymunk Spaces together (physics.batched: persistent
Spaces, batched body I/O, the controller, observations and rewards compiled, the 8 moves in
lockstep), for each ``--physics-envs`` count and each ``--num-worlds`` (the physics pool is
filled before the timing too; the vector env builds its pool worlds' Spaces when it is made).

Random actions (pre-drawn), the default reward and end-on-collision rule, so episodes are short
and resets frequent. Both modes run with the same kwargs; ``--num-worlds 0`` draws a fresh world
at every reset (the vector env in compiled batches, the scalar env in Python, ~0.3 ms each),
``--num-worlds K`` a fixed pool of K worlds generated before the timing (the same pool serves
both modes).

The figure is CPU time (``time.process_time``) per env-step, so other load on a shared machine
does not count against it; the reset and a warm-up (numba compilation, pool fill) are untimed.
The ratio is vector over sync.

    PYTHONPATH=$PWD python benchmarks/bench_envs.py --envs 256 --steps 2000
    PYTHONPATH=$PWD python benchmarks/bench_envs.py --num-worlds 0 1024 --envs 16 --steps 10 --sync-steps 10 --physics-envs 64 256
"""

from __future__ import annotations

import argparse
import gc
import time

import numpy as np

import gymnasium as gym
import gridnav  # noqa: F401  (registers the environments)
from gridnav.envs import CONTINUOUS_ENV_ID, GRID_ENV_ID, PHYSICS_ENV_ID
from gridnav.envs.config import GridNavConfig
from gridnav.envs.worlds import shared_pool


def run(mode: str, n: int, steps: int, kwargs: dict, seed: int = 0, env_id: str = GRID_ENV_ID,
        warmup: int = 50) -> tuple[float, int]:
    """(env-steps per CPU second, episodes ended) of ``steps`` timed vector steps of ``n`` envs,
    after an untimed reset, ``warmup`` steps and a garbage collection (each mode starts from a
    collected heap, so neither pays for the garbage the runs before it left: a vector env's
    pool Spaces, a sync env's PhysicsWorlds)."""
    env = gym.make_vec(env_id, num_envs=n, vectorization_mode=mode, **kwargs)
    rng = np.random.default_rng(seed)
    if env_id == CONTINUOUS_ENV_ID:
        actions = rng.uniform(-1, 1, size=(steps + warmup, n, 2)).astype(np.float32)
    else:
        actions = rng.integers(8, size=(steps + warmup, n))
    env.reset(seed=seed)
    for t in range(warmup):  # warm-up: numba compilation, pool fill
        env.step(actions[t])
    gc.collect()
    episodes = 0
    t0 = time.process_time()
    for t in range(warmup, warmup + steps):
        _, _, term, trunc, _ = env.step(actions[t])
        episodes += int(np.count_nonzero(term | trunc))
    dt = time.process_time() - t0
    env.close()
    return n * steps / dt, episodes


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=256)
    ap.add_argument("--steps", type=int, default=2000, help="vector steps timed (the sync run does --sync-steps)")
    ap.add_argument("--sync-steps", type=int, default=200)
    ap.add_argument("--num-worlds", type=int, nargs="*", default=[1024, 0])
    ap.add_argument("--features", default="dist+dir")
    ap.add_argument("--physics-envs", type=int, nargs="*", default=[64], help="env counts of the physics runs (0: skip)")
    ap.add_argument("--physics-steps", type=int, default=200, help="vector steps timed per physics run")
    ap.add_argument("--physics-sync-steps", type=int, default=50, help="sync steps timed per physics run")
    args = ap.parse_args(argv)
    print(f"gridnav/GridNav-v0, {args.envs} envs, features={args.features}, random actions, 1 process,"
          " CPU time per env-step")
    for k in args.num_worlds:
        kwargs = dict(features=args.features, num_worlds=k)
        if k:  # fill the pool once, outside the timing (both modes share it)
            cfg = GridNavConfig(**kwargs)
            shared_pool(cfg.world_config, cfg.world_seed, k, cfg.rays).fill(np.arange(k))
        vec, ep_v = run("vector_entry_point", args.envs, args.steps, kwargs)
        sync, ep_s = run("sync", args.envs, args.sync_steps, kwargs)
        label = f"pool of {k} worlds" if k else "fresh world per episode"
        print(f"  {label:26s} vector {vec:12,.0f} steps/s ({ep_v / (args.envs * args.steps):.3f} ends/step)"
              f" | sync {sync:10,.0f} steps/s | ratio {vec / sync:6.1f}x")
    for n in (n for n in args.physics_envs if n):
        physics(args, n)


def physics(args, n: int) -> None:
    """The physics envs' lines: each env id, each ``--num-worlds``, ``n`` envs."""
    print(f"physics envs, {n} envs, features={args.features}, random actions, 1 process, CPU time per env-step")
    for env_id in (PHYSICS_ENV_ID, CONTINUOUS_ENV_ID):
        for k in args.num_worlds:
            kwargs = dict(features=args.features, num_worlds=k)
            if k:  # the physics envs' pool (their diagonal rule), filled outside the timing
                cfg = GridNavConfig(**kwargs, diagonal="no-corner-cut")
                shared_pool(cfg.world_config, cfg.world_seed, k, cfg.rays).fill(np.arange(k))
            vec, ep_v = run("vector_entry_point", n, args.physics_steps, kwargs, env_id=env_id, warmup=5)
            sync, _ = run("sync", n, args.physics_sync_steps, kwargs, env_id=env_id, warmup=5)
            label = f"pool of {k} worlds" if k else "fresh world per episode"
            print(f"  {env_id:33s} {label:24s} vector {vec:8,.0f} steps/s ({ep_v / (n * args.physics_steps):.3f}"
                  f" ends/step) | sync {sync:7,.0f} steps/s | ratio {vec / sync:5.1f}x", flush=True)


if __name__ == "__main__":
    main()
