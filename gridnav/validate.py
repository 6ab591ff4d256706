"""Field validators shared by every configuration object: each raises :class:`ConfigError`
naming the field, the value and the allowed range, or returns the value in its canonical type."""

from __future__ import annotations

import math
from numbers import Integral, Real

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


def check_choice(field: str, value, choices) -> str:
    """``value`` if it is one of ``choices``."""
    if value not in choices:
        raise ConfigError(field, value, "one of " + ", ".join(map(str, choices)))
    return value
