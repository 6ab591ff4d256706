"""Invalid-action masking for the RL policies of the 8 moves: a move the rays show blocked is
masked, by the one legality-from-readings rule of :mod:`gridnav.legality` (the rule bug2, the
mapping planner, the GRU and the egomap model act by). sb3-contrib's MaskablePPO reads the
masks through ``action_masks()`` (its convention); a saved masked policy applies the same rule
when it acts in ``gridnav evaluate``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from ..directions import rule_code
from ..envs import PHYSICS_ENV_ID
from ..envs.config import GridNavConfig, split_env_kwargs
from ..errors import ConfigError
from ..legality import observation_legal_moves


def mask_setting(env_id: str, env_kwargs: dict) -> tuple[int, int]:
    """(rays, rule code) of the training masks of ``env_id`` with ``env_kwargs``: the env's ray
    count and its diagonal rule, no-corner-cut on the physics env (a circle cannot make a
    diagonal move past a blocked corner: the physics backend's rule). ConfigError when the
    observation has no rays (``features="patch"``)."""
    cfg = GridNavConfig(**split_env_kwargs(dict(env_kwargs))[0])
    if cfg.features == "patch":
        raise ConfigError("mask", True, "False with features='patch' (masking reads the rays, which a patch "
                          "observation does not hold)")
    return cfg.rays, rule_code("no-corner-cut" if env_id == PHYSICS_ENV_ID else cfg.diagonal)


class ObservationMasks(gym.Wrapper):
    """``action_masks()`` for a scalar env that has none (the physics env): the legal moves of
    the last observation's rays (:func:`gridnav.legality.observation_legal_moves`)."""

    def __init__(self, env: gym.Env, rays: int, rule: int):
        super().__init__(env)
        self._rays, self._rule, self._obs = rays, rule, None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        out = self.env.step(action)
        self._obs = out[0]
        return out

    def action_masks(self) -> np.ndarray:
        return observation_legal_moves(self._obs[None], self._rays, self._rule)[0]
