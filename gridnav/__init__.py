"""gridnav: learned navigation in random 2D grid worlds."""

from ._version import __version__
from .dataset import DatasetConfig, generate_dataset, load_dataset, rebuild_world, save_dataset
from .errors import (
    ConfigError, DatasetError, GridnavError, MapError, NoPathError, WorldGenerationError,
)
from .expert import astar, distance_field, optimal_moves
from .sensors import grid_sensors
from .world import GridWorld, WorldConfig, generate_world

__all__ = [
    "WorldConfig", "GridWorld", "generate_world", "grid_sensors", "astar", "distance_field",
    "optimal_moves", "DatasetConfig", "generate_dataset", "rebuild_world", "load_dataset",
    "save_dataset", "ConfigError", "DatasetError", "GridnavError", "MapError", "NoPathError",
    "WorldGenerationError",
]

from .envs import register_envs as _register_envs  # noqa: E402

_register_envs()  # gridnav/GridNav-v0 for gymnasium.make, when Gymnasium is installed
