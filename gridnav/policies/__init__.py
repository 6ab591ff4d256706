"""Policies that use only the robot's observations and its own past: the classical local
planners ``bug2`` (:mod:`.bug2`) and ``mapping`` (:mod:`.mapping`, A* on the robot's own
optimistic map), and the belief maps they and the learned memory policies share (:mod:`.beliefs`)."""

from .beliefs import BeliefMaps, egocentric_crops, goal_cells
from .bug2 import Bug2Policy, line_cells
from .mapping import MappingPolicy

__all__ = ["BeliefMaps", "Bug2Policy", "MappingPolicy", "egocentric_crops", "goal_cells", "line_cells"]
