"""Gymnasium environments of gridnav (core layer: no physics, no viz).

``register_envs()`` (called by ``import gridnav`` when Gymnasium is installed) registers
``gridnav/GridNav-v0``: the exact grid, ``Discrete(8)`` moves, with a native vector env
(``gymnasium.make_vec(ID, num_envs=N, vectorization_mode="vector_entry_point")``). Keyword
arguments: :class:`gridnav.envs.config.GridNavConfig`.
"""

from __future__ import annotations

GRID_ENV_ID = "gridnav/GridNav-v0"
"""Gymnasium ID of the grid environment."""

__all__ = ["GRID_ENV_ID", "register_envs", "GridNavEnv", "GridNavVectorEnv", "GridNavConfig"]


def register_envs() -> bool:
    """Register gridnav's environments with Gymnasium; False (and nothing done) when Gymnasium
    is not installed. Safe to call more than once."""
    try:
        import gymnasium
    except ImportError:
        return False
    if GRID_ENV_ID not in gymnasium.registry:
        gymnasium.register(
            GRID_ENV_ID,
            entry_point="gridnav.envs.grid_env:GridNavEnv",
            vector_entry_point="gridnav.envs.grid_vector:GridNavVectorEnv",
        )
    return True


def __getattr__(name):  # lazy: importing gridnav.envs does not import gymnasium
    if name == "GridNavEnv":
        from .grid_env import GridNavEnv

        return GridNavEnv
    if name == "GridNavVectorEnv":
        from .grid_vector import GridNavVectorEnv

        return GridNavVectorEnv
    if name == "GridNavConfig":
        from .config import GridNavConfig

        return GridNavConfig
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
