"""Gymnasium environments of gridnav (core layer: no physics, no viz).

``register_envs()`` (called by ``import gridnav`` when Gymnasium is installed) registers
``gridnav/GridNav-v0``: the exact grid, ``Discrete(8)`` moves, with a native vector env
(``gymnasium.make_vec(ID, num_envs=N, vectorization_mode="vector_entry_point")``). Keyword
arguments: :class:`gridnav.envs.config.GridNavConfig`.

It also registers the physics environments ``gridnav/PhysicsNav-v0`` (Discrete(8) moves) and
``gridnav/PhysicsNavContinuous-v0`` (a Box(2) velocity command), which live in the physics
layer (:mod:`physics.envs`): their entry points are strings, so registering imports nothing and
the core never imports physics; pymunk is imported when one is made.
"""

from __future__ import annotations

from .config import GridNavConfig
from .grid_env import GridNavEnv
from .grid_vector import GridNavVectorEnv

GRID_ENV_ID = "gridnav/GridNav-v0"
"""Gymnasium ID of the grid environment."""
PHYSICS_ENV_ID = "gridnav/PhysicsNav-v0"
"""Gymnasium ID of the physics environment with the 8 moves (physics.envs.PhysicsNavEnv)."""
CONTINUOUS_ENV_ID = "gridnav/PhysicsNavContinuous-v0"
"""Gymnasium ID of the physics environment with velocity commands (physics.envs)."""

_ENTRY_POINTS = {
    GRID_ENV_ID: ("gridnav.envs.grid_env:GridNavEnv", "gridnav.envs.grid_vector:GridNavVectorEnv"),
    PHYSICS_ENV_ID: ("physics.envs:PhysicsNavEnv", "physics.envs:PhysicsNavVectorEnv"),
    CONTINUOUS_ENV_ID: ("physics.envs:PhysicsNavContinuousEnv", "physics.envs:PhysicsNavContinuousVectorEnv"),
}

__all__ = ["GRID_ENV_ID", "PHYSICS_ENV_ID", "CONTINUOUS_ENV_ID", "register_envs", "GridNavEnv", "GridNavVectorEnv", "GridNavConfig"]


def register_envs() -> bool:
    """Register gridnav's environments with Gymnasium; False (and nothing done) when Gymnasium
    is not installed. Safe to call more than once."""
    try:
        import gymnasium
    except ImportError:
        return False
    for env_id, (entry, vector) in _ENTRY_POINTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=entry, vector_entry_point=vector)
    return True
