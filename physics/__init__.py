"""physics: the gridnav worlds as pymunk spaces.

A :class:`PhysicsWorld` holds one grid world as a pymunk Space (blocked cells as boxes on the
static body, four edge segments, a circular agent on a dynamic body pulled by a kinematic
control body) and implements the rollout backend interface of :mod:`gridnav.backend`.
Importing this package registers it there as the backend "physics". The fidelity study (how far
its sensors and moves differ from the grid's) is an experiment: :mod:`gridnav.experiments.fidelity`.
"""

from gridnav.backend import register_backend

from .config import PhysicsConfig
from .contacts import Contact, ContactLog
from .evalbatch import PhysicsBatch
from .continuous import ExpertDrive, drive_episodes
from .geometry import AGENT_CATEGORY, SENSOR_FILTER, merged_rectangles
from .replay import Replay, expert_replay, is_squeeze, replay_path
from .sensors import CORNER_EPS, SensorRays
from .world import NOISE_STREAM, DriveResult, PhysicsOutcome, PhysicsWorld, noise_streams


def make_backend(world, config, seed: int, index: int) -> PhysicsWorld:
    """The backend registry's factory: world ``index`` of an evaluation with seed ``seed``, under
    ``config.options`` (an EvalConfig's PhysicsConfig; None: the defaults), with its sensor and
    actuation noise streams from :func:`noise_streams` (seed, index), with ``config.rays`` range
    sensors."""
    sensor_rng, actuation_rng = noise_streams(seed, index)
    return PhysicsWorld(world, config.options, rng=sensor_rng, actuation_rng=actuation_rng, rays=config.rays)


# a circle cannot squeeze past a corner, so the expert's optimum (and labels) in physics forbid it
register_backend("physics", make_backend, diagonal="no-corner-cut", options=PhysicsConfig, drive=drive_episodes,
                 batch=PhysicsBatch.make)

__all__ = [
    "PhysicsConfig", "PhysicsWorld", "SensorRays", "merged_rectangles", "AGENT_CATEGORY", "SENSOR_FILTER",
    "CORNER_EPS", "Replay", "replay_path", "expert_replay", "is_squeeze", "PhysicsOutcome", "DriveResult",
    "Contact", "ContactLog", "ExpertDrive", "drive_episodes", "PhysicsBatch", "NOISE_STREAM", "noise_streams", "make_backend",
]
