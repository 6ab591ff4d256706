"""Batched simulation: the native vector envs against Gymnasium's sync mode, same seeds and
actions, same results, and how many env-steps a second each gives (CPU time).

    python examples/vector_envs.py --envs 64 --steps 50
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import gridnav  # noqa: F401  (registers the environments)
from gridnav.envs import CONTINUOUS_ENV_ID, GRID_ENV_ID, PHYSICS_ENV_ID

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--envs", type=int, default=64)
ap.add_argument("--steps", type=int, default=50, help="vector steps (the first 5 untimed; at least 6)")
args = ap.parse_args()

for env_id in (GRID_ENV_ID, PHYSICS_ENV_ID, CONTINUOUS_ENV_ID):
    rng = np.random.default_rng(0)
    shape = (args.steps, args.envs, 2) if env_id == CONTINUOUS_ENV_ID else (args.steps, args.envs)
    actions = rng.uniform(-1, 1, shape).astype(np.float32) if env_id == CONTINUOUS_ENV_ID else rng.integers(8, size=shape)
    rates, trace = {}, {}
    for mode in ("vector_entry_point", "sync"):
        env = gym.make_vec(env_id, args.envs, vectorization_mode=mode, walls=2)
        obs, _ = env.reset(seed=7)
        t0, rewards, ends = None, [], 0
        for t, a in enumerate(actions):
            if t == 5:  # the first steps compile and fill caches: untimed
                t0 = time.process_time()
            obs, r, term, trunc, _ = env.step(a)
            rewards.append(r)
            ends += int((term | trunc).sum())
        rates[mode] = args.envs * (args.steps - 5) / (time.process_time() - t0)
        trace[mode] = (obs, np.array(rewards))
        env.close()
    same = all(np.allclose(a, b, atol=1e-6) for a, b in zip(trace["vector_entry_point"], trace["sync"]))
    print(f"{env_id:<32} vector {rates['vector_entry_point']:>10,.0f} steps/s  sync {rates['sync']:>9,.0f} steps/s  "
          f"x{rates['vector_entry_point'] / rates['sync']:.1f}  {ends} episode ends  same results: {same}")
