"""physics: the gridnav worlds as pymunk spaces.

A :class:`PhysicsWorld` holds one grid world as a pymunk Space (blocked cells as boxes on the
static body, four edge segments, a circular agent on a kinematic body) and implements the
rollout backend interface of :mod:`gridnav.backend`. Importing this package registers it there
as the backend "physics". The fidelity study (how far its sensors and moves differ from the
grid's) is an experiment: :mod:`gridnav.experiments.fidelity`.
"""

import numpy as np

from gridnav.backend import register_backend

from .config import PhysicsConfig
from .replay import Replay, expert_replay, is_squeeze, replay_path
from .world import AGENT_CATEGORY, CORNER_EPS, SENSOR_FILTER, PhysicsWorld, SensorRays, merged_rectangles

NOISE_STREAM = 0x6E6F6973  # "nois": sensor noise of evaluation world i is SeedSequence(seed, (NOISE_STREAM, i))


def noise_rng(seed: int, index: int) -> np.random.Generator:
    """The sensor-noise generator of evaluation world ``index`` under evaluation ``seed``: its own
    stream, disjoint from the world's (``gridnav.evaluate.eval_rng``) and from every dataset run's."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(NOISE_STREAM, index))))


def backend_factory(world, config, seed: int, index: int) -> PhysicsWorld:
    """The "physics" backend: ``world`` as a :class:`PhysicsWorld` under ``config.physics``
    (an EvalConfig's; None: defaults), its noise drawn from :func:`noise_rng`."""
    return PhysicsWorld(world, config.physics, rng=noise_rng(seed, index))


register_backend("physics", backend_factory)

__all__ = [
    "PhysicsConfig", "PhysicsWorld", "SensorRays", "merged_rectangles", "AGENT_CATEGORY", "SENSOR_FILTER",
    "CORNER_EPS", "Replay", "replay_path", "expert_replay", "is_squeeze", "NOISE_STREAM", "noise_rng",
    "backend_factory",
]
