"""Closed-loop evaluation of a continuous-command policy (SAC or PPO on
``gridnav/PhysicsNavContinuous-v0``) in fresh evaluation worlds, through the environment itself.

gridnav.evaluate's closed loop asks a policy for one of the 8 moves; a velocity command has no
place there, so these episodes run in the continuous env (:class:`physics.envs.PhysicsNavContinuousEnv`)
on the evaluation worlds of :func:`gridnav.evaluate.eval_worlds`, world
``i`` with the physics noise streams ``noise_streams(seed, i)`` that the evaluation's physics
backend gives world ``i``. The policy is asked row by row: a batched float32 matmul can differ
in the last bit with the batch size, and the dynamics would amplify it, so the episodes do not
depend on ``batch`` (tested).

Metrics per episode: success (the env's arrival within ``goal_radius``), SPL = success * L /
max(L, P) with L the optimal 8-connected path cost (A*, no-corner-cut, start centre to goal
centre) and P the agent's continuous path length (world units, one segment per command; an
any-angle path can be shorter than L, so the ratio is capped at 1), collision (a contact began
in the episode), timeout (truncated at the env's step limit), steps and path length.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from gridnav.envs import CONTINUOUS_ENV_ID
from gridnav.errors import ConfigError
from gridnav.evaluate import eval_worlds
from gridnav.expert import astar_with_cost
from gridnav.rl.policy import PolicyNet, load_policy
from gridnav.validate import check_int

from .envs import PhysicsNavContinuousEnv


def evaluate_continuous(policy, n_worlds: int = 1000, seed: int = 0, env_kwargs: dict | None = None,
                        batch: int = 100, progress: Callable[[int, int], None] | None = None) -> tuple[dict, list[dict]]:
    """(summary, episodes) of ``policy`` on ``n_worlds`` evaluation worlds of ``seed``.

    ``policy``: a box :class:`gridnav.rl.PolicyNet` or a policy directory (then its saved env
    keyword arguments are used, updated by ``env_kwargs``); ``batch``: envs stepped together.
    The summary holds ``episodes``, ``success_rate``, ``spl``, ``collision_rate``,
    ``timeout_rate``, ``mean_steps``, ``mean_path_length`` (world units); each episode dict
    success, spl, collision, timeout, steps, path_length, optimal_cost.
    """
    check_int("n_worlds", n_worlds, 1)
    check_int("batch", batch, 1)
    kwargs = {}
    if not isinstance(policy, PolicyNet):
        policy, meta = load_policy(policy)
        if meta.get("env") != CONTINUOUS_ENV_ID:
            raise ConfigError("policy", meta.get("env"), f"a policy trained on {CONTINUOUS_ENV_ID}")
        kwargs = dict(meta.get("env_kwargs", {}))
    if policy.kind != "box":
        raise ConfigError("policy", "a policy of the 8 moves", "a continuous (box) policy; use gridnav.evaluate")
    kwargs.update(env_kwargs or {})
    first = PhysicsNavContinuousEnv(**kwargs)
    worlds = eval_worlds(first.config.grid.world_config, n_worlds, seed)
    episodes: list[dict] = []
    envs = [first] + [PhysicsNavContinuousEnv(**kwargs) for _ in range(min(batch, n_worlds) - 1)]
    for lo in range(0, n_worlds, batch):
        ids = list(range(lo, min(lo + batch, n_worlds)))
        obs = np.stack([envs[k].reset(seed=seed, options={"world": worlds[i], "noise": (seed, i)})[0]
                        for k, i in enumerate(ids)])
        eps = [{"success": False, "collision": False, "timeout": False, "steps": 0} for _ in ids]
        active = list(range(len(ids)))
        while active:
            still = []
            for k in active:
                o, _, te, tr, info = envs[k].step(policy.act(obs[k:k + 1])[0])
                obs[k] = o
                e = eps[k]
                e["steps"] += 1
                e["collision"] |= bool(info["collision"])
                if te or tr:
                    e["success"] = bool(info["is_success"])
                    e["timeout"] = bool(tr and not te)
                else:
                    still.append(k)
            active = still
        for k, i in enumerate(ids):
            w = worlds[i]
            _, cost = astar_with_cost(w.occupancy, w.start, w.goal, "no-corner-cut")
            p = float(envs[k].path_length)
            e = eps[k]
            e.update(path_length=p, optimal_cost=float(cost),
                     spl=float(e["success"]) * (cost / max(cost, p) if max(cost, p) > 0 else 1.0))
            episodes.append(e)
        if progress is not None:
            progress(len(episodes), n_worlds)
    for e in envs:
        e.close()
    return summarize_continuous(episodes), episodes


def summarize_continuous(episodes: list[dict]) -> dict:
    """Means of the per-episode metrics (see :func:`evaluate_continuous`)."""
    n = len(episodes)
    mean = lambda key: float(np.mean([float(e[key]) for e in episodes])) if n else math.nan  # noqa: E731
    return {"episodes": n, "success_rate": mean("success"), "spl": mean("spl"), "collision_rate": mean("collision"),
            "timeout_rate": mean("timeout"), "mean_steps": mean("steps"), "mean_path_length": mean("path_length")}
