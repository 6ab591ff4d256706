"""physics: the gridnav worlds as pymunk spaces.

A :class:`PhysicsWorld` holds one grid world as a pymunk Space (blocked cells as boxes on the
static body, four edge segments, a circular agent on a kinematic body) and implements the
rollout backend interface of :mod:`gridnav.backend`. The fidelity study (how far its sensors
and moves differ from the grid's) is an experiment: :mod:`gridnav.experiments.fidelity`.
"""

from .config import PhysicsConfig
from .replay import Replay, expert_replay, is_squeeze, replay_path
from .world import AGENT_CATEGORY, CORNER_EPS, SENSOR_FILTER, PhysicsWorld, SensorRays, merged_rectangles

__all__ = [
    "PhysicsConfig", "PhysicsWorld", "SensorRays", "merged_rectangles", "AGENT_CATEGORY", "SENSOR_FILTER",
    "CORNER_EPS", "Replay", "replay_path", "expert_replay", "is_squeeze",
]
