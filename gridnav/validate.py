"""Field validators shared by every configuration object: each raises :class:`ConfigError`
naming the field, the value and the allowed range, or returns the value in its canonical type."""

from __future__ import annotations

import math
from numbers import Integral, Number, Real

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
        raise ConfigError(field, brief(value), "an integer" + (f" in {_interval(lo, hi, False, False)}"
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
        raise ConfigError(field, brief(value), f"a number in {where}")
    try:
        v = float(value)
    except OverflowError:  # an integer beyond float64
        v = math.inf
    if not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)) \
            or (hi is not None and (v >= hi if hi_open else v > hi)):
        raise ConfigError(field, value, f"a finite number in {where}")
    return v


def check_bool(field: str, value) -> bool:
    """``value`` if it is True or False (a Python bool: it goes into JSON as it is)."""
    if not isinstance(value, bool):
        raise ConfigError(field, brief(value), "True or False")
    return value


def check_choice(field: str, value, choices) -> str:
    """``value`` if it is one of ``choices`` (a string or a number: an array, a list or any other
    object is refused, never compared)."""
    if not (isinstance(value, (str, Number)) and value in choices):
        raise ConfigError(field, brief(value), "one of " + ", ".join(map(str, choices)))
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


def check_cell_inside(field: str, value, shape: tuple[int, int]) -> tuple[int, int]:
    """``value`` as an (x, y) cell of a grid of ``shape`` (height, width)."""
    try:
        x, y = value
        if not all(isinstance(v, (Integral, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in (x, y)):
            raise TypeError
    except (TypeError, ValueError):
        raise ConfigError(field, brief(value), "an (x, y) pair of integers") from None
    x, y = int(x), int(y)
    h, w = shape
    if not (0 <= x < w and 0 <= y < h):
        raise ConfigError(field, (x, y), f"a cell inside the {w}x{h} grid, not outside it")
    return x, y


def check_cell(field: str, value, occ: np.ndarray) -> tuple[int, int]:
    """``value`` as a free (x, y) cell of the grid ``occ`` (``occ[y, x]`` False)."""
    x, y = check_cell_inside(field, value, occ.shape)
    if occ[y, x]:
        raise ConfigError(field, (x, y), "a free cell, not a blocked one")
    return x, y


def brief(value, limit: int = 80):
    """``value`` itself when its repr is one short line, else a description of its type (and
    shape): what a ConfigError shows of an argument, so the message stays one line."""
    try:
        text = repr(value)
    except Exception:  # a repr that fails is described by its type
        text = "\n"
    if "\n" not in text and len(text) <= limit:
        return value
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    size = f" of {len(value)} items" if isinstance(value, (list, tuple, dict)) else ""
    return f"a {type(value).__name__}{size}"


def _a(noun: str) -> str:
    return ("an " if noun[:1] in "AEIOU" else "a ") + noun


def check_seed(field: str, value) -> int:
    """``value`` as a root seed (a SeedSequence entropy): an integer in [0, MAX_SEED]."""
    return check_int(field, value, 0, MAX_SEED)


def check_instance(field: str, value, cls: type, what: str | None = None):
    """``value`` if it is an instance of ``cls`` (``what``: how the message names one)."""
    if not isinstance(value, cls):
        raise ConfigError(field, type(value).__name__, what or _a(cls.__name__))
    return value


def check_items(field: str, value, cls: type) -> list:
    """``value``, a list or tuple of instances of ``cls``, as a list (ConfigError naming the first
    item that is not one)."""
    if not isinstance(value, (list, tuple)):
        raise ConfigError(field, type(value).__name__, f"a list of {cls.__name__}s")
    for i, item in enumerate(value):
        if not isinstance(item, cls):
            raise ConfigError(f"{field}[{i}]", type(item).__name__, _a(cls.__name__))
    return list(value)


def check_methods(field: str, value, methods: tuple[str, ...], what: str, optional: bool = False):
    """``value`` if each of ``methods`` is a callable attribute of it (what a policy, an executor
    or a backend is asked for), or None when ``optional``; ``what`` names the expected kind."""
    if value is None and optional:
        return None
    if not all(callable(getattr(value, m, None)) for m in methods):
        raise ConfigError(field, type(value).__name__, ("None or " if optional else "") + what)
    return value


def check_callable(field: str, value):
    """``value`` if it is None or callable (a progress callback)."""
    if value is not None and not callable(value):
        raise ConfigError(field, brief(value), "None or a callable")
    return value


def as_array(value) -> np.ndarray:
    """``np.asarray(value)``, or an empty object array for what numpy cannot hold (ragged nesting,
    a failing ``__array__``), which every array check refuses."""
    try:
        return np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        return np.empty(0, dtype=object)


def check_real_array(field: str, value, shape: tuple, what: str, kinds: str = "iuf",
                     min_len: int = 0) -> np.ndarray:
    """``value`` as a float64 array of finite numbers of ``shape`` (None: any length on that axis,
    at least ``min_len`` on the first), from an array or nested lists of dtype kind in ``kinds``
    (``iuf``: integers or floats; ``iu``: integers): bools, strings and objects are refused,
    never converted. ``what`` describes the expected value."""
    a = as_array(value)
    ok = (a.dtype.kind in kinds and a.ndim == len(shape) and (a.ndim == 0 or a.shape[0] >= min_len)
          and all(want is None or want == got for want, got in zip(shape, a.shape)))
    if ok:
        a = a.astype(np.float64)
        ok = bool(np.isfinite(a).all())
    if not ok:
        raise ConfigError(field, brief(value), what)
    return a


def check_columns(field: str, value, names, optional=()) -> dict:
    """``value``, a dict holding the columns ``names`` (and perhaps ``optional``), each a 1-D
    array of finite numbers, all of one length, as a dict whose checked columns are float64."""
    want = "a dict of equal-length 1-D columns of finite numbers: " + ", ".join(names)
    if not isinstance(value, dict):
        raise ConfigError(field, type(value).__name__, want)
    out, n = dict(value), None
    for name in [*names, *(k for k in optional if k in value)]:
        if name not in value:
            raise ConfigError(field, f"a dict without {name!r}", want)
        out[name] = check_real_array(f"{field}[{name!r}]", value[name], (n,), want)
        n = len(out[name])
    return out


def check_policy(field: str, value):
    """``value`` if it has the callable ``reset`` and ``act`` of a policy (the interface of
    :class:`gridnav.policy.Policy`, which closed-loop evaluation drives)."""
    return check_methods(field, value, ("reset", "act"), "a policy (gridnav.policy.Policy: reset and act)")
