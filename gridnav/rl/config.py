"""The configuration of a reinforcement-learning run on ``gridnav/GridNav-v0``."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ..errors import ConfigError
from ..validate import check_choice, check_int, check_number

ALGOS = ("ppo", "dqn")
"""Algorithms of stable-baselines3 gridnav trains (discrete moves)."""


def _default_env() -> dict:
    return {"features": "dist+dir", "walls": 0, "shaping_gamma": 0.99}


@dataclass(frozen=True)
class RLConfig:
    """One training run: algorithm, environment, budget, seed and network."""

    algo: str = "ppo"
    """``ppo`` or ``dqn``."""
    env: dict = field(default_factory=_default_env)
    """Keyword arguments of gridnav/GridNav-v0 (see gridnav.envs.config.GridNavConfig)."""
    steps: int = 200_000
    """Environment steps of training (summed over the parallel envs)."""
    seed: int = 0
    """Seeds the network initialisation, the algorithm and the environments (env i: seed + i)."""
    n_envs: int = 8
    """Parallel environments."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the policy (and value / Q) network."""
    learning_rate: float = 3e-4
    """Adam step size."""
    gamma: float = 0.99
    """Discount (keep the env's shaping_gamma equal to it, so shaping leaves the optimum alone)."""
    n_steps: int = 256
    """PPO: steps per env per rollout."""
    batch_size: int = 256
    """Minibatch size (PPO and DQN)."""
    n_epochs: int = 10
    """PPO: passes over each rollout."""
    ent_coef: float = 0.01
    """PPO: entropy bonus."""
    buffer_size: int = 100_000
    """DQN: replay buffer transitions."""
    exploration_fraction: float = 0.3
    """DQN: fraction of training over which epsilon falls from 1 to 0.05."""
    threads: int = 1
    """torch intra-op threads while training (restored afterwards); small networks run fastest
    on one, and more oversubscribe a shared machine."""

    def __post_init__(self):
        check_choice("algo", self.algo, ALGOS)
        if not isinstance(self.env, dict):
            raise ConfigError("env", self.env, "a dict of GridNav-v0 keyword arguments")
        check_int("steps", self.steps, 1)
        check_int("seed", self.seed, 0)
        check_int("n_envs", self.n_envs, 1, 1024)
        if not self.hidden or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.hidden):
            raise ConfigError("hidden", self.hidden, "a non-empty tuple of positive integers")
        check_number("learning_rate", self.learning_rate, 0.0, 1.0, lo_open=True)
        check_number("gamma", self.gamma, 0.0, 1.0)
        check_int("n_steps", self.n_steps, 2)
        check_int("batch_size", self.batch_size, 2)
        check_int("n_epochs", self.n_epochs, 1)
        check_number("ent_coef", self.ent_coef, 0.0)
        check_int("buffer_size", self.buffer_size, 1)
        check_number("exploration_fraction", self.exploration_fraction, 0.0, 1.0)
        check_int("threads", self.threads, 1, 256)
        from ..envs.config import GridNavConfig

        GridNavConfig(**self.env)  # validates the env's keyword arguments now

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RLConfig":
        d = dict(d)
        d["hidden"] = tuple(d.get("hidden", (64, 64)))
        return cls(**d)
