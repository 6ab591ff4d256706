"""The closed loop of velocity-command policies: the physics backend's ``drive`` runner
(:class:`gridnav.backend.BackendSpec`), which :func:`gridnav.evaluate.run_episodes` calls for a
policy with ``continuous = True`` (SAC or PPO on ``gridnav/PhysicsNavContinuous-v0``, or
:class:`ExpertDrive`), so ``gridnav evaluate --backend physics`` scores a continuous policy with
the metrics, intervals and deviation buckets of every other.

Episode i plays world i in a :class:`physics.envs.PhysicsNavContinuousEnv` built from the
policy's ``env_kwargs`` (the env it was trained on; ``EvalConfig.options``, when given, replaces
its physics), with the physics noise streams ``noise_streams(seed, first_index + i)`` that the
8-move backend gives world i. The policy is asked row by row: a batched float32 matmul can differ
in the last bit with the batch size, and the dynamics would amplify it, so the episodes do not
depend on how many run together (tested).

Each step is one command, held for the env's ``control_period``. Its status is ``collision``
when a contact began during it, else ``drove``. An episode ends as ``success`` on arrival (the
centre within ``goal_radius`` of the goal centre), as ``collision`` on a contact when
``EvalConfig.on_collision`` is ``end``, as ``timeout`` when the env truncates it (its
``max_steps`` commands, the horizon the policy trained with). The path length is the driven
one (one segment per command), so SPL = success * L / max(L, P) with L the no-corner-cut optimum
between the cell centres: an any-angle path can be shorter than L, and the ratio is capped at 1.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Sequence

import numpy as np

from gridnav.errors import ConfigError
from gridnav.evaluate import Episode, new_episode
from gridnav.expert import astar
from gridnav.policy import Policy
from gridnav.world import GridWorld

from .envconfig import PhysicsNavConfig
from .envs import PhysicsNavContinuousEnv


def _env(policy, config, shapes: set) -> PhysicsNavContinuousEnv:
    kwargs = dict(getattr(policy, "env_kwargs", None) or {})
    if config.options is not None:
        kwargs["physics"] = asdict(config.options)
    kwargs["end_on_collision"] = config.on_collision == "end"
    kwargs["diagonal"] = config.expert_rule
    if len(shapes) == 1 and len({*next(iter(shapes))}) == 1:  # square worlds: the env's size
        kwargs["size"] = next(iter(shapes))[0]
    return PhysicsNavContinuousEnv(**kwargs)


def drive_episodes(policy: Policy, worlds: Sequence[GridWorld], config, seed: int = 0,
                   first_index: int = 0) -> list[Episode]:
    """The episodes of the continuous ``policy`` on ``worlds`` (see the module docstring); the
    physics backend's ``drive`` runner."""
    env = _env(policy, config, {w.occupancy.shape for w in worlds})
    if env.config.grid.features == "patch":
        raise ConfigError("policy", policy.name, "a continuous policy observing a feature set (not patch)")
    policy.reset(worlds, config.expert_rule, first_index)
    episodes = []
    for i, world in enumerate(worlds):
        obs, _ = env.reset(seed=seed, options={"world": world, "noise": (seed, first_index + i)})
        ep, dist, mask = new_episode(world, config.expert_rule)
        ep.cells.append(tuple(env.cell))
        ep.positions.append(tuple(env.position))
        row = np.array([i], dtype=np.int64)
        while True:
            x, y = env.cell
            a = np.asarray(policy.command(obs[None], row, np.array([env.position])), dtype=np.float64).reshape(-1)
            ep.optimal.append(int(mask[y, x]))
            ep.sensors.append(env.readings.copy())
            obs, _, terminated, truncated, info = env.step(a)
            ep.actions.append((float(a[0]), float(a[1])))
            ep.statuses.append("collision" if info["collision"] else "drove")
            ep.trajectory.append(np.array([env.position]))
            ep.contacts.append(())
            ep.sim_time.append(info["sim_time"])
            ep.cells.append(tuple(env.cell))
            ep.positions.append(tuple(env.position))
            if terminated or truncated:
                ep.outcome = "success" if info["is_success"] else "collision" if terminated else "timeout"
                break
        ep.path_length = float(env.path_length)
        cx, cy = env.cell
        ep.final_cost_to_go = 0.0 if ep.outcome == "success" else float(dist[cy, cx])
        episodes.append(ep)
    env.close()
    return episodes


def _turns(path: np.ndarray) -> np.ndarray:
    """The cells of a path where it changes direction, with its two ends."""
    d = np.diff(path, axis=0)
    keep = np.r_[True, np.any(d[1:] != d[:-1], axis=1), True]
    return path[keep]


class ExpertDrive(Policy):
    """The A* expert as velocity commands: along its no-corner-cut path, each command heads for
    the centre of the next cell where the path turns (or its goal), at top speed while that is
    more than two commands' travel away and within that at the speed that covers half the
    distance in one command, so it stops there before turning (at top speed the controller's
    bounded force would carry it into the wall ahead); the centre counts as reached within
    ``reach``. It reads the agents' positions (not the observation); ``env_kwargs``: the
    continuous env's keyword arguments it drives."""

    name = "expert-drive"
    continuous = True

    def __init__(self, env_kwargs: dict | None = None, reach: float = 0.05):
        self.env_kwargs = dict(env_kwargs or {})
        cfg = PhysicsNavConfig.from_kwargs(dict(self.env_kwargs), True)
        self._step = cfg.physics.max_speed * cfg.control_period
        self.reach = float(reach)

    def reset(self, worlds, diagonal, first_index=0):
        self._paths = [_turns(np.array(astar(w.occupancy, w.start, w.goal, "no-corner-cut"), dtype=np.float64)) + 0.5
                       for w in worlds]
        self._next = [1] * len(worlds)

    def command(self, obs, episodes, positions):
        out = np.zeros((len(episodes), 2))
        for k, e in enumerate(np.asarray(episodes).tolist()):
            path, p = self._paths[e], np.asarray(positions[k], dtype=np.float64)
            j = self._next[e]
            while j < len(path) - 1 and np.hypot(*(path[j] - p)) <= self.reach:
                j += 1
            self._next[e] = j
            d = path[j] - p
            n = float(np.hypot(*d))
            out[k] = d / max(n, 2.0 * self._step) if n > 0 else 0.0  # half the way in one command near it
        return out
