"""Float functions that give the same bits on every IEEE-754 machine.

numpy and libm pick their transcendental kernels at run time (numpy's AVX-512 ``arctan2``
differs in the last bit from its AVX2 one; glibc's ``hypot`` and ``atan2`` are not correctly
rounded and differ between versions and architectures). The functions here use only
correctly rounded operations (``+ - * /`` and ``sqrt`` on float64, in a fixed order, no fused
multiply-add), so their results are bit-identical on any CPU; see docs/design.md, "What is
reproducible where".

- :func:`atan2_cw` is ``atan2`` with the bearing convention of gridnav (clockwise from north,
  in [0, 2*pi)), within 1 ulp of the exact value (within 0.6 ulp on cell offsets) (``tests/test_portable.py`` measures it
  against 300-bit arithmetic).
- :func:`norm` is ``sqrt(dx*dx + dy*dy)``: correctly rounded whenever ``dx*dx + dy*dy`` is
  exact, as it is for cell offsets (integers below 2**26).
- :data:`TAN_SIXTEENTHS` are the correctly rounded ``tan(m*pi/16)``, m = 0..4 (the 16- and
  32-ray step vectors are built from them).

The constants are computed at import with :mod:`decimal` (correctly rounded decimal
arithmetic at 50 digits), then rounded once to float64.
"""

from __future__ import annotations

import decimal
from decimal import Decimal

import numpy as np
from numba import njit

_CTX = decimal.Context(prec=50)


def _half_angle(t: Decimal) -> Decimal:
    """tan(a/2) from t = tan(a), 0 <= a < pi/2: t / (1 + sqrt(1 + t^2))."""
    c = _CTX
    return c.divide(t, c.add(1, c.sqrt(c.add(1, c.multiply(t, t)))))


def _atan_decimal(x: Decimal) -> Decimal:
    """atan(x) for 0 <= x <= 1 to about 45 digits: two half-angle steps, then the Taylor series."""
    c = _CTX
    x = _half_angle(_half_angle(x))
    z = c.multiply(x, x)
    term, total, k = x, x, 1
    while True:
        term = c.multiply(term, -z)
        nxt = c.add(total, c.divide(term, 2 * k + 1))
        if nxt == total:
            break
        total, k = nxt, k + 1
    return c.multiply(total, 4)


def _hi_lo(v: Decimal) -> tuple[float, float]:
    hi = float(v)
    return hi, float(_CTX.subtract(v, Decimal(hi)))


_PI = _CTX.multiply(_atan_decimal(Decimal(1)), 4)
_TABLE_N = 32
_ATAN = [_hi_lo(_atan_decimal(_CTX.divide(Decimal(k), _TABLE_N))) for k in range(_TABLE_N + 1)]
ATAN_HI = np.array([h for h, _ in _ATAN])
"""atan(k/32), k = 0..32, correctly rounded."""
ATAN_LO = np.array([lo for _, lo in _ATAN])
"""atan(k/32) - ATAN_HI[k], rounded: the part ATAN_HI cannot hold."""
_QUARTERS = [_hi_lo(_CTX.multiply(_PI, Decimal(n) / 2)) for n in range(5)]
QUARTER_HI = np.array([h for h, _ in _QUARTERS])
"""n * pi/2, n = 0..4, correctly rounded."""
QUARTER_LO = np.array([lo for _, lo in _QUARTERS])
TWO_PI = float(QUARTER_HI[4])
"""2*pi as a float64 (the same value as ``2.0 * math.pi``)."""


_TAN_EIGHTH = _half_angle(Decimal(1))  # tan(pi/8), from tan(pi/4) = 1
_TAN_THREE_EIGHTHS = _CTX.add(1, _CTX.sqrt(Decimal(2)))  # tan(3 pi/8) = 1 + sqrt 2
TAN_SIXTEENTHS = np.array([float(t) for t in (Decimal(0), _half_angle(_TAN_EIGHTH), _TAN_EIGHTH,
                                              _half_angle(_TAN_THREE_EIGHTHS), Decimal(1))])
"""tan(m*pi/16), m = 0..4, correctly rounded (0, 0.19891..., 0.41421..., 0.66817..., 1)."""

_K_THIRD, _K_FIFTH, _K_SEVENTH, _K_NINTH = -1.0 / 3.0, 1.0 / 5.0, -1.0 / 7.0, 1.0 / 9.0


@njit(cache=True, inline="always")
def _atan_ratio(p, q):
    """atan(p/q) for 0 <= p <= q, q > 0, as (hi, lo) with hi + lo its value: atan(c) from the
    table at the c = k/32 nearest p/q, plus atan(u) for u = (p - c q) / (q + c p) (= (r - c) /
    (1 + r c), |u| <= 1/64) by its Taylor series to u^9 (error below 2^-66). u is formed from p
    and q, not from the rounded ratio: for integers (cell offsets) its numerator and denominator
    are exact, so u is one correctly rounded division."""
    k = int((p / q) * _TABLE_N + 0.5)
    c = k / _TABLE_N
    u = (p - c * q) / (q + c * p)
    z = u * u
    poly = u * (z * (_K_THIRD + z * (_K_FIFTH + z * (_K_SEVENTH + z * _K_NINTH))))
    return ATAN_HI[k], (u + poly) + ATAN_LO[k]


@njit(cache=True, inline="always")
def two_sum(a, b):
    """(a + b rounded, its exact rounding error) (Knuth's TwoSum)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


_SPLIT = 134217729.0  # 2**27 + 1: Dekker's splitter for float64


@njit(cache=True, inline="always")
def two_prod(a, b):
    """(a * b rounded, its exact rounding error) (Dekker's product, without FMA; as CPython's
    ``dl_mul``), exact unless a product under- or overflows."""
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True)
def atan2_cw(dx, dy):
    """The bearing of the vector (dx, dy) (x east, y north): radians clockwise from north, in
    [0, 2*pi); 0 for (0, 0), NaN if either is not finite. Bit-identical on every machine."""
    ax = abs(dx)
    ay = abs(dy)
    if not (ax < np.inf and ay < np.inf):
        return np.nan
    if ax == 0.0 and ay == 0.0:
        return 0.0
    swap = ax > ay
    hi, lo = _atan_ratio(ay, ax) if swap else _atan_ratio(ax, ay)
    # (quarter turns n, sign s): the bearing is n*pi/2 + s*atan(min/max) in each eighth
    if dx >= 0.0:
        if dy >= 0.0:
            n, s = (1, -1.0) if swap else (0, 1.0)
        else:
            n, s = (1, 1.0) if swap else (2, -1.0)
    else:
        if dy < 0.0:
            n, s = (3, -1.0) if swap else (2, 1.0)
        else:
            n, s = (3, 1.0) if swap else (4, -1.0)
    head, err = two_sum(QUARTER_HI[n], s * hi)
    a = head + (err + (QUARTER_LO[n] + s * lo))
    return 0.0 if a >= TWO_PI else a


@njit(cache=True)
def _atan2_cw_many(dx, dy, out):
    for i in range(dx.size):
        out[i] = atan2_cw(dx[i], dy[i])


def bearings(dx, dy) -> np.ndarray:
    """:func:`atan2_cw` over arrays (broadcast) -> float64 array of the broadcast shape."""
    x, y = np.broadcast_arrays(np.asarray(dx, dtype=np.float64), np.asarray(dy, dtype=np.float64))
    out = np.empty(x.shape)
    _atan2_cw_many(np.ascontiguousarray(x).ravel(), np.ascontiguousarray(y).ravel(), out.reshape(-1))
    return out


def norm(dx, dy) -> np.ndarray:
    """``sqrt(dx*dx + dy*dy)`` over arrays (broadcast), float64: the Euclidean length, exact
    up to one correctly rounded sqrt when the squares' sum is exact (integer offsets)."""
    x = np.asarray(dx, dtype=np.float64)
    y = np.asarray(dy, dtype=np.float64)
    return np.sqrt(x * x + y * y)
