"""stable-baselines3's VecEnv over a gridnav env's native vector env (``vector_entry_point``), so
SB3 steps N worlds in one call: GridNav-v0's compiled kernel, or the physics envs' batched loop.

SB3 expects same-step autoreset (the observation after a done is the next episode's first, the
last one in ``info["terminal_observation"]``); the native env resets on the next step
(Gymnasium 1.x), so the adapter resets the finished sub-envs itself, right after the step,
through the native env's ``reset_mask``. Sub-env i is seeded ``seed + i`` and then draws its
worlds from its own stream: the episodes are those of SB3's DummyVecEnv of N scalar GridNavEnvs
seeded the same way (tested), several times faster.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ..envs import GRID_ENV_ID, register_envs
from ..legality import observation_legal_moves


class NativeVecEnv(VecEnv):
    """An SB3 VecEnv of ``num_envs`` ``env_id`` envs (default gridnav/GridNav-v0) with keyword
    arguments ``env_kwargs``.

    ``info`` per env: ``is_success``, ``collision``, ``optimal_actions``, SB3's
    ``TimeLimit.truncated`` (a time-out, so the value is bootstrapped) and, on a done,
    ``terminal_observation``. With ``masks`` (rays, rule code; gridnav.rl.masking.mask_setting)
    each sub-env answers ``action_masks()`` (sb3-contrib's convention, through ``env_method``):
    the moves its current observation's rays show legal (gridnav.legality).
    """

    def __init__(self, num_envs: int, env_kwargs: dict, seed: int = 0, env_id: str = GRID_ENV_ID,
                 masks: tuple[int, int] | None = None):
        import gymnasium

        register_envs()
        self.venv = gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                                       **env_kwargs).unwrapped
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self._box = not hasattr(self.venv.single_action_space, "n")
        self._seed = seed
        self._seeded = False
        self._actions = None
        self._masks, self._obs = masks, None

    def action_masks(self) -> np.ndarray:
        """(num_envs, 8) bool: the legal moves of every sub-env's current observation."""
        return observation_legal_moves(self._obs, *self._masks)

    def reset(self):
        seed = None if self._seeded else self._seed
        self._seeded = True
        obs, _ = self.venv.reset(seed=seed)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._obs = obs
        return obs

    def step_async(self, actions) -> None:
        if self._box:
            self._actions = np.asarray(actions, dtype=np.float32).reshape((self.num_envs,) + self.action_space.shape)
        else:
            self._actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)

    def step_wait(self):
        obs, rew, term, trunc, info = self.venv.step(self._actions)
        done = term | trunc
        infos = [{"is_success": bool(s), "collision": bool(c), "optimal_actions": int(o),
                  "TimeLimit.truncated": bool(tr and not te)}
                 for s, c, o, te, tr in zip(info["is_success"], info["collision"], info["optimal_actions"],
                                            term, trunc)]
        if done.any():
            idx = np.flatnonzero(done)
            for i in idx:
                infos[i]["terminal_observation"] = obs[i].copy()
            obs, _ = self.venv.reset(options={"reset_mask": done})
        self._obs = obs
        return obs, rew.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    # -- the rest of SB3's VecEnv interface -----------------------------------
    def get_attr(self, attr_name, indices=None):
        if attr_name == "action_masks" and self._masks is not None:
            return [self.action_masks for _ in self._get_indices(indices)]
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        if method_name == "action_masks" and self._masks is not None:
            masks = self.action_masks()
            return [masks[i] for i in self._get_indices(indices)]
        return [getattr(self.venv, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]

    def seed(self, seed=None):
        self._seed, self._seeded = (0 if seed is None else int(seed)), False
        return [None if seed is None else int(seed) + i for i in range(self.num_envs)]

    def get_images(self):
        return list(self.venv.render() or [])
