"""gridnav: learned navigation in random 2D grid worlds."""

__version__ = "0.1.0"

from .dataset import DatasetConfig, generate_dataset, load_dataset, rebuild_world, save_dataset  # noqa: E402
from .errors import (  # noqa: E402
    ConfigError, DatasetError, GridnavError, MapError, NoPathError, WorldGenerationError,
)
from .expert import astar, distance_field, optimal_moves  # noqa: E402
from .sensors import grid_sensors  # noqa: E402
from .world import GridWorld, WorldConfig, generate_world  # noqa: E402

__all__ = [
    "WorldConfig", "GridWorld", "generate_world", "grid_sensors", "astar", "distance_field",
    "optimal_moves", "DatasetConfig", "generate_dataset", "rebuild_world", "load_dataset",
    "save_dataset", "ConfigError", "DatasetError", "GridnavError", "MapError", "NoPathError",
    "WorldGenerationError",
]

from .envs import register_envs as _register_envs  # noqa: E402

_register_envs()  # gridnav/GridNav-v0 for gymnasium.make, when Gymnasium is installed
