"""The library's exception types. Each message is one line that names the problem."""

from __future__ import annotations


class GridnavError(Exception):
    """Base of every error gridnav raises on purpose."""


class ConfigError(GridnavError, ValueError):
    """A configuration field holds a value outside its allowed range."""

    def __init__(self, field: str, value: object, allowed: str):
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"{field}: {value!r} is not allowed; expected {allowed}")

    def __reduce__(self):  # picklable, so it crosses process (and Ray task) boundaries intact
        return type(self), (self.field, self.value, self.allowed)


class WorldGenerationError(GridnavError, RuntimeError):
    """The generator could not meet a constraint within its bounded number of attempts."""


class NoPathError(GridnavError, RuntimeError):
    """There is no path between two cells under the given diagonal rule."""


class DatasetError(GridnavError, ValueError):
    """A file is missing, unreadable, or not a gridnav dataset."""


class OutputPathError(GridnavError, OSError):
    """An output path cannot be written (a folder where a file should go, or the reverse)."""


class MapError(GridnavError, ValueError):
    """A map file is malformed (a bad header, ragged or missing rows, unknown cells, a missing image;
    an ASCII map also without exactly one S and one G where a world needs them)."""


class ModelFileError(GridnavError, ValueError):
    """A saved model is missing, unreadable, tampered with, or in a format that could run code on
    load (pickle), so it is refused."""


class FeatureSetMismatchError(GridnavError, ValueError):
    """A model is given features of another feature set than the one it was trained on."""


class ExecutorError(GridnavError):
    """The executor could not run a job (a lost worker, an unreachable cluster): one line."""


class ResetNeeded(GridnavError, RuntimeError):
    """An environment was stepped before its first ``reset()``."""
