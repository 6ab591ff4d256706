"""The configuration of a reinforcement-learning run on a gridnav environment (the grid, or the
physics ones, which gridnav.rl reaches only through their Gymnasium IDs: the core never imports
physics)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ..envs import CONTINUOUS_ENV_ID, GRID_ENV_ID, PHYSICS_ENV_ID, register_envs
from ..errors import ConfigError
from ..validate import MAX_MODEL_SEED, check_bool, check_choice, check_int, check_number
from .masking import mask_setting

ALGOS = ("ppo", "dqn", "sac", "recurrent-ppo")
"""Algorithms the ``gridnav rl`` command accepts: stable-baselines3's, and sb3-contrib's
RecurrentPPO (an LSTM policy) as ``recurrent-ppo``."""

ACTION_KINDS = {"ppo": ("discrete", "box"), "dqn": ("discrete",), "sac": ("box",), "recurrent-ppo": ("discrete",)}
"""The action spaces each algorithm handles: Discrete(8) moves or a Box velocity command."""

MASKABLE = ("ppo", "recurrent-ppo")
"""Algorithms ``mask=True`` applies to: ppo trains as sb3-contrib's MaskablePPO; recurrent-ppo
(sb3-contrib has no maskable recurrent PPO) trains unmasked and its saved policy masks when it
acts."""

TRAINABLE = {"discrete": ("ppo", "dqn", "recurrent-ppo"), "box": ("ppo", "sac")}
"""What :func:`gridnav.rl.train` trains, by action kind."""

ENV_ACTIONS = {GRID_ENV_ID: "discrete", PHYSICS_ENV_ID: "discrete", CONTINUOUS_ENV_ID: "box"}
"""Action kind of each gridnav environment ID (the physics ones are registered by ``physics``)."""


def check_algo_env(algo: str, env_id: str) -> str:
    """The env's action kind; ConfigError when ``algo`` or ``env_id`` is unknown, the algorithm
    cannot act in that action space (dqn on a Box, sac on Discrete moves), or gridnav cannot
    train that pair yet."""
    check_choice("algo", algo, ALGOS)
    kind = ENV_ACTIONS.get(env_id)
    if kind is None:
        raise ConfigError("env", env_id, "one of " + ", ".join(ENV_ACTIONS))
    if kind not in ACTION_KINDS[algo]:
        other = "Discrete(8) moves" if kind == "discrete" else "a Box action"
        raise ConfigError("algo", algo, f"an algorithm for {other} ({', '.join(a for a in ALGOS if kind in ACTION_KINDS[a])}) "
                          f"since {env_id} has {other}")
    if algo not in TRAINABLE.get(kind, ()):
        raise ConfigError("algo", algo, f"one of {', '.join(TRAINABLE.get(kind, ()))} (what gridnav.rl trains on {env_id})")
    return kind


def validate_env_kwargs(env_id: str, kwargs: dict) -> None:
    """ConfigError now for bad keyword arguments of ``env_id``, by the ``check_kwargs`` of the
    class Gymnasium's registry names for it (the layer that owns the env; no world is built)."""
    import gymnasium
    from gymnasium.envs.registration import load_env_creator

    register_envs()
    load_env_creator(gymnasium.spec(env_id).entry_point).check_kwargs(dict(kwargs))


def _default_env() -> dict:
    # No shaping: with end-on-collision, phi = 0 at every terminal state makes a crash cancel the
    # progress bonus banked before it, so shaping adds variance and no signal (see docs/rl.md).
    return {"features": "dist+dir", "walls": 0}


@dataclass(frozen=True)
class RLConfig:
    """One training run: algorithm, environment, budget, seed and network."""

    algo: str = "ppo"
    """``ppo`` (either action kind), ``dqn`` (Discrete moves) or ``sac`` (the Box env)."""
    env: dict = field(default_factory=_default_env)
    """Keyword arguments of the environment (gridnav.envs.config.GridNavConfig's; the physics
    envs add ``physics`` and, continuous, ``control_period``, ``goal_radius``, ``progress_scale``)."""
    env_id: str = GRID_ENV_ID
    """Gymnasium ID of the environment."""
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
    """Minibatch size (PPO, DQN and SAC)."""
    n_epochs: int = 10
    """PPO: passes over each rollout."""
    gae_lambda: float = 0.95
    """PPO: GAE lambda."""
    ent_coef: float = 0.01
    """PPO: entropy bonus."""
    buffer_size: int = 100_000
    """DQN and SAC: replay buffer transitions."""
    exploration_fraction: float = 0.3
    """DQN: fraction of training over which epsilon falls from 1 to exploration_final_eps."""
    exploration_final_eps: float = 0.05
    """DQN: the final epsilon."""
    learning_starts: int = 1000
    """DQN and SAC: random steps before learning (at most a tenth of ``steps``)."""
    train_freq: int = 4
    """DQN and SAC: env steps (per env) between updates."""
    gradient_steps: int = 1
    """DQN and SAC: gradient steps per update."""
    target_update_interval: int = 1000
    """DQN: env steps between target-network copies."""
    scale_obs: bool = True
    """Pass observations through the fixed transform of gridnav.rl.preprocess (bounds onto
    [-1, 1], sensors as nearness, the bearing as sine and cosine) inside the policy, saved with
    it; False: raw observations."""
    tau: float = 0.005
    """SAC: soft update coefficient of the target networks."""
    vec_env: str = "native"
    """``native``: the env's own vector env (``vector_entry_point``: GridNav-v0's compiled one,
    the physics envs' batched loop) behind an SB3 adapter; ``sb3``: SB3's DummyVecEnv of scalar
    envs (the same episodes; tested)."""
    threads: int = 1
    """torch intra-op threads while training (restored afterwards); small networks run fastest
    on one, and more oversubscribe a shared machine."""
    mask: bool = False
    """Invalid-action masking (gridnav.rl.masking): a move the rays show blocked is masked by the
    legality-from-readings rule of gridnav.legality. ppo: sb3-contrib's MaskablePPO, masked in
    training and in the saved policy; recurrent-ppo: masked in the saved policy only (acting),
    sb3-contrib having no maskable recurrent PPO. Discrete envs with a ray observation only."""
    lstm_hidden: int = 64
    """recurrent-ppo: units of the LSTM (actor and critic each have one)."""
    lstm_layers: int = 1
    """recurrent-ppo: stacked LSTM layers."""

    def __post_init__(self):
        check_algo_env(self.algo, self.env_id)
        if not isinstance(self.env, dict):
            raise ConfigError("env", self.env, "a dict of the environment's keyword arguments")
        check_int("steps", self.steps, 1)
        check_int("seed", self.seed, 0, MAX_MODEL_SEED)  # SB3 seeds numpy's legacy MT19937: 32 bits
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
        check_number("tau", self.tau, 0.0, 1.0, lo_open=True)
        check_int("threads", self.threads, 1, 256)
        check_number("gae_lambda", self.gae_lambda, 0.0, 1.0)
        check_number("exploration_final_eps", self.exploration_final_eps, 0.0, 1.0)
        for name in ("learning_starts", "train_freq", "gradient_steps", "target_update_interval"):
            check_int(name, getattr(self, name), 0 if name == "learning_starts" else 1)
        check_choice("vec_env", self.vec_env, ("native", "sb3"))
        check_bool("scale_obs", self.scale_obs)
        check_int("lstm_hidden", self.lstm_hidden, 1, 1024)
        check_int("lstm_layers", self.lstm_layers, 1, 4)
        check_bool("mask", self.mask)
        if self.mask and self.algo not in MASKABLE:
            raise ConfigError("mask", True, f"False with --algo {self.algo} (masking: {', '.join(MASKABLE)})")
        validate_env_kwargs(self.env_id, self.env)
        if self.mask:
            mask_setting(self.env_id, self.env)  # ConfigError for an observation without rays

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RLConfig":
        d = dict(d)
        d["hidden"] = tuple(d.get("hidden", (64, 64)))
        return cls(**d)


SAC_DEFAULTS = dict(env_id=CONTINUOUS_ENV_ID, steps=200_000, n_envs=1, learning_rate=3e-4,
                    batch_size=256, buffer_size=200_000, learning_starts=5000, train_freq=1, gradient_steps=1,
                    hidden=(64, 64))
"""The SAC settings of ``default_config("sac")`` (its env: the continuous physics one; one env, so
an update per transition, SB3's usual ratio: with 4 envs and train_freq 1 it is one per four).
200k steps take about 17 minutes of one core (~200 steps/s, the gradient steps most of it)."""

CONTINUOUS_OBSERVATION = {"rays": 16, "observe_velocity": True}
"""What ``default_config`` adds to the continuous env's keyword arguments, picked with SAC on
validation worlds at 100k steps (docs/rl.md): 0.255 success with 8 rays and no velocity, 0.440
with the velocity, 0.570 with it and 16 rays (0.525 with 32)."""

RECURRENT_DEFAULTS = dict(n_envs=32, n_steps=64, n_epochs=4, batch_size=1024, lstm_hidden=64, lstm_layers=1,
                          env={"features": "dist+dir", "walls": 0, "shaping_gamma": 0.99, "end_on_collision": False})
"""The recurrent-ppo settings of ``default_config("recurrent-ppo")``: 32 envs x 64 steps per
rollout, 4 epochs of minibatches of 1,024 (1,611 env-steps/s on the grid env with 3 walls,
against 400 with 8 envs x 128 steps, 10 epochs of 256: the LSTM's forward over a batch of 8 was
the cost); PPO's other defaults. Its env trains with the potential-based shaping on the
expert's cost-to-go (gamma = the algorithm's) and goes on after a collision (the penalty stays):
ending on one would make a crash far from the goal pay the shaping banked before it. Picked on
validation worlds (docs/rl.md): 3-wall grid success 0.913 with it, 0.693 without."""

BUDGETS = {("ppo", PHYSICS_ENV_ID): 1_000_000, ("recurrent-ppo", GRID_ENV_ID): 3_000_000,
           ("recurrent-ppo", PHYSICS_ENV_ID): 1_200_000}
"""Training steps of ``gridnav rl`` where the algorithm's default does not fit the env, each
at most about 17 minutes of one core (docs/rl.md): masked PPO on the physics env (0.954 on
0-wall worlds), recurrent PPO on the grid (0.968 on validation worlds with 3 walls, 0.931 at
2M steps) and in physics (0.905 with 3 walls)."""

DQN_DEFAULTS = dict(n_envs=4, learning_rate=5e-4, batch_size=128, buffer_size=100_000, exploration_fraction=0.3,
                    exploration_final_eps=0.02, learning_starts=1000, train_freq=1, gradient_steps=1,
                    target_update_interval=2000)
"""The DQN settings of ``default_config("dqn")`` (RLConfig's own defaults are PPO's)."""


def default_config(algo: str = "ppo", **overrides) -> RLConfig:
    """The default run of ``gridnav rl --algo ALGO`` (budget included: the env's of
    :data:`BUDGETS` where it has one), with ``overrides``."""
    base = {"dqn": DQN_DEFAULTS, "sac": SAC_DEFAULTS, "recurrent-ppo": RECURRENT_DEFAULTS}.get(algo, {})
    env_id = overrides.get("env_id", base.get("env_id", GRID_ENV_ID))
    if env_id == CONTINUOUS_ENV_ID:
        base = {**base, "env": {**base.get("env", _default_env()), **CONTINUOUS_OBSERVATION}}
    budget = {"steps": BUDGETS[algo, env_id]} if (algo, env_id) in BUDGETS else {}
    return RLConfig(**{"algo": algo, **base, **budget, **overrides})
