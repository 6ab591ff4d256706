"""Reinforcement-learning baselines on gridnav's Gymnasium environments (stable-baselines3).

``train(RLConfig(...))`` -> TrainResult (a PolicyNet, the learning curve); ``result.save(dir)``
writes safetensors + JSON; ``RLPolicy.load(dir)`` is a gridnav.evaluate Policy (the 8 moves;
``algo="recurrent-ppo"``, sb3-contrib's RecurrentPPO: a RecurrentRLPolicy carrying its LSTM state
per episode; ``mask=True``: moves the rays show blocked are masked, gridnav.rl.masking);
a continuous policy (SAC or PPO on gridnav/PhysicsNavContinuous-v0) loads as a
ContinuousRLPolicy, which gridnav.evaluate drives on the physics backend (its ``drive`` loop). Importing this package imports torch (it is not imported by ``import gridnav``).
"""

from .config import ALGOS, RLConfig, check_algo_env, default_config
from .policy import PolicyNet, RecurrentRLPolicy, RLPolicy, load_policy, save_policy
from .recurrent import RecurrentPolicyNet
from .train import LearningCurve, TrainResult, train

__all__ = ["ALGOS", "RLConfig", "check_algo_env", "default_config", "PolicyNet", "RLPolicy", "RecurrentPolicyNet", "RecurrentRLPolicy", "load_policy", "save_policy", "LearningCurve",
           "TrainResult", "train"]
