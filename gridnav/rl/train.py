"""Training stable-baselines3 PPO / DQN / SAC (and sb3-contrib's MaskablePPO and RecurrentPPO) on
gridnav's environments: seeded, silent (progress through a callback), returning the learning
curve and a gridnav PolicyNet (recurrent-ppo: a RecurrentPolicyNet)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..envs import register_envs
from ..envs.config import GridNavConfig, split_env_kwargs
from ..errors import ConfigError
from .config import RLConfig
from .masking import ObservationMasks, mask_setting
from .policy import PolicyNet, from_sb3, save_policy
from .recurrent import RecurrentPolicyNet
from .preprocess import ObsTransform, transform_spec
from .vec import NativeVecEnv


@dataclass
class LearningCurve:
    """One row per finished training episode, in the order they ended."""

    timesteps: np.ndarray
    """Training steps done when the episode ended."""
    returns: np.ndarray
    """Undiscounted episode return."""
    lengths: np.ndarray
    """Episode length, steps."""
    success: np.ndarray
    """Whether the episode reached the goal."""

    def windowed(self, window: int = 100) -> dict[str, np.ndarray]:
        """Running means over the last ``window`` episodes: timesteps, return, success."""
        n = len(self.returns)
        if n == 0:
            return {"timesteps": np.zeros(0), "return": np.zeros(0), "success": np.zeros(0)}
        c_r = np.cumsum(np.r_[0.0, self.returns])
        c_s = np.cumsum(np.r_[0.0, self.success.astype(float)])
        hi = np.arange(1, n + 1)
        lo = np.maximum(0, hi - window)
        return {"timesteps": self.timesteps, "return": (c_r[hi] - c_r[lo]) / (hi - lo),
                "success": (c_s[hi] - c_s[lo]) / (hi - lo)}

    def to_dict(self) -> dict:
        return {"timesteps": self.timesteps.tolist(), "returns": self.returns.tolist(),
                "lengths": self.lengths.tolist(), "success": self.success.tolist()}


@dataclass
class TrainResult:
    config: RLConfig
    net: PolicyNet | RecurrentPolicyNet
    """The greedy policy, weights copied from the SB3 model."""
    curve: LearningCurve
    wall_time: float
    """Seconds the training took."""
    model: object
    """The stable-baselines3 model (in memory only; gridnav never saves its zip)."""
    steps_done: int = 0
    """Env steps trained: ``config.steps`` rounded up to the algorithm's whole rollouts (PPO
    collects n_steps x n_envs at a time)."""

    def save(self, out_dir):
        """safetensors + JSON into ``out_dir`` (see gridnav.rl.policy.save_policy)."""
        info = {"algo": self.config.algo, "config": self.config.to_dict(), "wall_time_s": self.wall_time,
                "steps_done": self.steps_done,
                "episodes": int(len(self.curve.returns)),
                "final_success": float(self.curve.windowed()["success"][-1]) if len(self.curve.returns) else None}
        return save_policy(self.net, out_dir, self.config.env, info, env_id=self.config.env_id)


ON_POLICY = ("ppo", "recurrent-ppo")
"""Algorithms that collect whole rollouts (progress is reported at each rollout's end)."""


def make_train_env(config: RLConfig):
    """SB3 vector env of ``config.n_envs`` envs (env i seeded ``seed + i``) with episode
    statistics: the env's native vector env behind :class:`gridnav.rl.vec.NativeVecEnv`, or
    SB3's DummyVecEnv of Monitor-wrapped scalar envs (``vec_env="sb3"``), made by Gymnasium ID.
    With ``config.mask`` and ppo, the env answers ``action_masks()`` (gridnav.rl.masking)."""
    from stable_baselines3.common.vec_env import VecMonitor

    register_envs()
    masks = mask_setting(config.env_id, config.env) if config.mask and config.algo == "ppo" else None
    if config.vec_env == "native":
        return VecMonitor(NativeVecEnv(config.n_envs, dict(config.env), seed=config.seed, env_id=config.env_id,
                                       masks=masks), info_keywords=("is_success",))
    from stable_baselines3.common.env_util import make_vec_env

    def wrap(env):  # the grid env has its own action_masks(); the physics env gets them from its rays
        if masks is None or hasattr(env.unwrapped, "action_masks"):
            return env
        return ObservationMasks(env, *masks)

    return make_vec_env(config.env_id, n_envs=config.n_envs, seed=config.seed, env_kwargs=dict(config.env),
                        wrapper_class=wrap)


def _extractor(config: RLConfig, observation_space):
    """policy_kwargs entries of the features extractor: the fixed observation transform of
    gridnav.rl.preprocess (the identity with ``scale_obs=False``)."""
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    grid = GridNavConfig(**split_env_kwargs(config.env)[0])
    spec = transform_spec(observation_space, grid.features, config.scale_obs, grid.rays)

    class Preprocess(BaseFeaturesExtractor):
        def __init__(self, space):
            t = ObsTransform(spec)
            super().__init__(space, t.out_dim)
            self.transform = t

        def forward(self, obs):
            return self.transform(obs)

    return {"features_extractor_class": Preprocess}


def _contrib():
    """The sb3-contrib package; ConfigError with an install hint when it is missing."""
    try:
        import sb3_contrib
    except ImportError:
        raise ConfigError("algo", "recurrent-ppo or --mask", "an algorithm of stable-baselines3 unless sb3-contrib "
                          "is installed (pip install 'sb3-contrib>=2.9,<2.10')") from None
    return sb3_contrib


def _build(config: RLConfig, env):
    import torch
    from stable_baselines3 import DQN, PPO, SAC

    ext = _extractor(config, env.observation_space)
    if config.algo == "recurrent-ppo":
        return _contrib().RecurrentPPO(
            "MlpLstmPolicy", env, learning_rate=config.learning_rate, n_steps=config.n_steps,
            batch_size=config.batch_size, n_epochs=config.n_epochs, gamma=config.gamma, gae_lambda=config.gae_lambda,
            ent_coef=config.ent_coef, seed=config.seed, device="cpu", verbose=0,
            policy_kwargs=dict(net_arch=dict(pi=list(config.hidden), vf=list(config.hidden)),
                               activation_fn=torch.nn.Tanh, lstm_hidden_size=config.lstm_hidden,
                               n_lstm_layers=config.lstm_layers, **ext))
    if config.algo == "ppo":
        algo = _contrib().MaskablePPO if config.mask else PPO
        return algo("MlpPolicy", env, learning_rate=config.learning_rate, n_steps=config.n_steps,
                   batch_size=config.batch_size, n_epochs=config.n_epochs, gamma=config.gamma,
                   gae_lambda=config.gae_lambda, ent_coef=config.ent_coef, seed=config.seed, device="cpu",
                   verbose=0, policy_kwargs=dict(net_arch=dict(pi=list(config.hidden), vf=list(config.hidden)),
                                                 activation_fn=torch.nn.Tanh, **ext))
    if config.algo == "dqn":
        return DQN("MlpPolicy", env, learning_rate=config.learning_rate, buffer_size=config.buffer_size,
                   batch_size=config.batch_size, gamma=config.gamma,
                   learning_starts=min(config.learning_starts, config.steps // 10),
                   exploration_fraction=config.exploration_fraction,
                   exploration_final_eps=config.exploration_final_eps, train_freq=config.train_freq,
                   gradient_steps=config.gradient_steps, target_update_interval=config.target_update_interval,
                   seed=config.seed, device="cpu", verbose=0,
                   policy_kwargs=dict(net_arch=list(config.hidden), activation_fn=torch.nn.ReLU, **ext))
    if config.algo == "sac":
        return SAC("MlpPolicy", env, learning_rate=config.learning_rate, buffer_size=config.buffer_size,
                   batch_size=config.batch_size, gamma=config.gamma, tau=config.tau,
                   learning_starts=min(config.learning_starts, config.steps // 10), train_freq=config.train_freq,
                   gradient_steps=config.gradient_steps, seed=config.seed, device="cpu", verbose=0,
                   policy_kwargs=dict(net_arch=list(config.hidden), activation_fn=torch.nn.ReLU, **ext))
    raise ConfigError("algo", config.algo, "ppo, dqn or sac (gridnav.rl.config.TRAINABLE)")


def train(config: RLConfig, progress: Callable[[int, int, dict], None] | None = None) -> TrainResult:
    """Train ``config.algo`` for ``config.steps`` environment steps.

    ``progress(done_steps, total_steps, stats)`` is called after every rollout (PPO) or every
    1,000 steps (DQN, SAC) and once at the end, ``stats`` holding the running ``success`` and ``return`` over the last
    100 episodes. Nothing is printed or written.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    ts: list[int] = []
    rets: list[float] = []
    lens: list[int] = []
    succ: list[bool] = []

    def stats() -> dict:
        k = slice(-100, None)
        return {"episodes": len(rets), "success": float(np.mean(succ[k])) if succ else float("nan"),
                "return": float(np.mean(rets[k])) if rets else float("nan")}

    class _Curve(BaseCallback):
        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"]):
                ep = info.get("episode")
                if done and ep is not None:
                    ts.append(self.num_timesteps)
                    rets.append(float(ep["r"]))
                    lens.append(int(ep["l"]))
                    succ.append(bool(info.get("is_success", False)))
            if progress is not None and config.algo not in ON_POLICY and self.num_timesteps % 1000 < self.training_env.num_envs:
                progress(min(self.num_timesteps, config.steps), config.steps, stats())
            return True

        def _on_rollout_end(self) -> None:
            if progress is not None and config.algo in ON_POLICY:
                progress(min(self.num_timesteps, config.steps), config.steps, stats())

        def _on_training_end(self) -> None:
            if progress is not None:
                progress(min(self.num_timesteps, config.steps), config.steps, stats())

    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        env = make_train_env(config)
        model = _build(config, env)
        # SB3's default logger makes a folder $TMPDIR/SB3-<time> on every learn(), even silent.
        from stable_baselines3.common.logger import Logger

        model.set_logger(Logger(folder=None, output_formats=[]))
        t0 = time.perf_counter()
        model.learn(total_timesteps=config.steps, callback=_Curve(), progress_bar=False)
        wall = time.perf_counter() - t0
        env.close()
    finally:
        torch.set_num_threads(threads)
    curve = LearningCurve(np.asarray(ts, dtype=np.int64), np.asarray(rets, dtype=np.float64),
                          np.asarray(lens, dtype=np.int64), np.asarray(succ, dtype=np.bool_))
    return TrainResult(config, from_sb3(model, config.algo, config.mask), curve, wall, model, int(model.num_timesteps))


def train_elsewhere(config: RLConfig) -> TrainResult:
    """:func:`train` as a job for an executor (a Ray task): the same seeded training; the greedy
    net and the curve travel back, the SB3 model (``model``) stays behind as None."""
    from dataclasses import replace

    return replace(train(config), model=None)
