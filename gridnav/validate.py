"""Field validators shared by every configuration object: each raises :class:`ConfigError`
naming the field, the value and the allowed range, or returns the value in its canonical type."""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

from .errors import ConfigError

MAX_SIZE = 1000
"""The largest grid side (WorldConfig, the environments, the CLI); bounds the cell columns of a
dataset file without metadata."""
MAX_RUNS = 2**40
"""The most runs a DatasetConfig (and so a dataset file) holds."""
MAX_SEED = 2**63 - 1
"""The largest root seed (a SeedSequence entropy) of datasets, evaluations and DAgger."""
MAX_MODEL_SEED = 2**32 - 1
"""The largest seed of a model's fit (scikit-learn's random_state), so of ``train``, ``dagger``
and the experiments, which seed their models with it."""
MIN_DT = 1e-4
"""The shortest physics control period (simulated seconds) physics.PhysicsConfig and
``gridnav fidelity --dt`` take: below it a move costs millions of pymunk steps."""
MAX_ATTEMPTS = 10**6
"""The most attempts WorldConfig may make at a world (each costs at most one search)."""


def _interval(lo, hi, lo_open: bool, hi_open: bool) -> str:
    def fmt(v):
        return str(v) if isinstance(v, Integral) else f"{v:g}"

    left = ("(" if lo_open else "[") + ("-inf" if lo is None else fmt(lo))
    right = ("inf" if hi is None else fmt(hi)) + (")" if hi_open or hi is None else "]")
    return f"{left}, {right}"


def check_int(field: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int in [lo, hi] (None: unbounded); bools and floats are refused."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ConfigError(field, value, "an integer" + (f" in {_interval(lo, hi, False, False)}"
                                                        if lo is not None or hi is not None else ""))
    value = int(value)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(field, value, f"an integer in {_interval(lo, hi, False, False)}")
    return value


def check_number(field: str, value, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False, hi_open: bool = False) -> float:
    """``value`` as a finite float in the interval (open ends as asked; None: unbounded)."""
    where = _interval(lo, hi, lo_open, hi_open)
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ConfigError(field, value, f"a number in {where}")
    v = float(value)
    if not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)) \
            or (hi is not None and (v >= hi if hi_open else v > hi)):
        raise ConfigError(field, value, f"a finite number in {where}")
    return v


def check_bool(field: str, value) -> bool:
    """``value`` if it is True or False (a Python bool: it goes into JSON as it is)."""
    if not isinstance(value, bool):
        raise ConfigError(field, value, "True or False")
    return value


def check_choice(field: str, value, choices) -> str:
    """``value`` if it is one of ``choices``."""
    if value not in choices:
        raise ConfigError(field, value, "one of " + ", ".join(map(str, choices)))
    return value


def check_grid(field: str, value) -> np.ndarray:
    """``value`` as a C-contiguous 2-D bool array (``occupancy[y, x]``, True = blocked), not empty."""
    try:
        occ = np.ascontiguousarray(value, dtype=np.bool_)
    except (TypeError, ValueError):
        raise ConfigError(field, type(value).__name__, "a 2-D boolean array indexed [y, x]") from None
    if occ.ndim != 2 or 0 in occ.shape:
        raise ConfigError(field, f"an array of shape {occ.shape}", "a 2-D boolean array indexed [y, x]")
    return occ


def check_cell(field: str, value, occ: np.ndarray) -> tuple[int, int]:
    """``value`` as a free (x, y) cell of the grid ``occ`` (``occ[y, x]`` False)."""
    try:
        x, y = value
        if not all(isinstance(v, (Integral, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in (x, y)):
            raise TypeError
    except (TypeError, ValueError):
        raise ConfigError(field, value, "an (x, y) pair of integers") from None
    x, y = int(x), int(y)
    h, w = occ.shape
    if not (0 <= x < w and 0 <= y < h):
        raise ConfigError(field, (x, y), f"a cell inside the {w}x{h} grid, not outside it")
    if occ[y, x]:
        raise ConfigError(field, (x, y), "a free cell, not a blocked one")
    return x, y
