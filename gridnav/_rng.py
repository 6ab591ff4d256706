"""Bit-exact numba port of ``Generator(PCG64(SeedSequence(seed).spawn(n)[run_id])).random()``,
and of the two-word spawn keys ``SeedSequence(seed, spawn_key=(k0, k1))`` (the environments'
worlds, :mod:`gridnav.streams`).

NumPy's SeedSequence costs ~25 us per child in Python, half of a whole run's budget, so dataset
generation (and the vector environment's fresh worlds) seed each stream here instead. The port
is checked word for word against NumPy in ``tests/test_rng.py`` (one-word keys) and
``tests/test_envs.py`` (two-word keys).
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint32, uint64

_INIT_A = uint32(0x43B0D7E5)
_MULT_A = uint32(0x931E8875)
_INIT_B = uint32(0x8B51F9DD)
_MULT_B = uint32(0x58F38DED)
_MIX_L = uint32(0xCA01F9DD)
_MIX_R = uint32(0x4973F715)
_POOL = 4
# PCG_DEFAULT_MULTIPLIER_128, as (high, low) 64-bit words.
_PCG_MUL_HI = uint64(2549297995355413924)
_PCG_MUL_LO = uint64(4865540595714422341)
_M32 = uint64(0xFFFFFFFF)


@njit(cache=True, inline="always")
def _hashmix(value, hc):
    value = uint32(value ^ hc[0])
    hc[0] = uint32(hc[0] * _MULT_A)
    value = uint32(value * hc[0])
    return uint32(value ^ (value >> uint32(16)))


@njit(cache=True, inline="always")
def _mix(x, y):
    r = uint32(uint32(_MIX_L * x) - uint32(_MIX_R * y))
    return uint32(r ^ (r >> uint32(16)))


@njit(cache=True)
def _words(value, out, n):
    """Little-endian 32-bit words of a non-negative int (at least one word)."""
    v = uint64(value)
    out[n] = uint32(v & _M32)
    n += 1
    v >>= uint64(32)
    while v:
        out[n] = uint32(v & _M32)
        n += 1
        v >>= uint64(32)
    return n


@njit(cache=True)
def _generate_state(ent, n):
    """``generate_state(4, uint64)`` of a SeedSequence whose assembled entropy is ``ent[:n]``."""
    pool = np.zeros(_POOL, dtype=np.uint32)
    hc = np.array([_INIT_A], dtype=np.uint32)
    for i in range(_POOL):
        pool[i] = _hashmix(ent[i] if i < n else uint32(0), hc)
    for s in range(_POOL):
        for d in range(_POOL):
            if s != d:
                pool[d] = _mix(pool[d], _hashmix(pool[s], hc))
    for s in range(_POOL, n):
        for d in range(_POOL):
            pool[d] = _mix(pool[d], _hashmix(ent[s], hc))
    words = np.zeros(8, dtype=np.uint32)
    h = _INIT_B
    for i in range(8):
        v = uint32(pool[i % _POOL] ^ h)
        h = uint32(h * _MULT_B)
        v = uint32(v * h)
        words[i] = uint32(v ^ (v >> uint32(16)))
    out = np.zeros(4, dtype=np.uint64)
    for i in range(4):
        out[i] = uint64(words[2 * i]) | (uint64(words[2 * i + 1]) << uint64(32))
    return out


@njit(cache=True)
def child_state(seed, run_id):
    """The 4 uint64 words ``SeedSequence(seed, spawn_key=(run_id,)).generate_state(4, uint64)``."""
    ent = np.zeros(8, dtype=np.uint32)
    n = _words(seed, ent, 0)
    if n < _POOL:  # entropy is zero-padded to the pool size when a spawn key follows
        n = _POOL
    n = _words(run_id, ent, n)
    return _generate_state(ent, n)


def entropy_words(seed: int) -> np.ndarray:
    """uint32 words of a non-negative int ``seed`` (any size) as SeedSequence assembles them ahead
    of a spawn key: little-endian, at least one, zero-padded to the pool size. The ``root`` of
    :func:`key_state`, computed once per seed."""
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed: {seed} is negative")
    words = [seed & 0xFFFFFFFF]
    seed >>= 32
    while seed:
        words.append(seed & 0xFFFFFFFF)
        seed >>= 32
    return np.array(words + [0] * (_POOL - len(words)), dtype=np.uint32)


@njit(cache=True)
def key_state(root, k0, k1):
    """The 4 uint64 words ``SeedSequence(seed, spawn_key=(k0, k1)).generate_state(4, uint64)``
    with ``root = entropy_words(seed)`` (``k0``, ``k1`` in [0, 2**63))."""
    m = root.shape[0]
    ent = np.zeros(m + 4, dtype=np.uint32)
    ent[:m] = root
    n = _words(k1, ent, _words(k0, ent, m))
    return _generate_state(ent, n)


@njit(cache=True, inline="always")
def _mulhi64(a, b):
    a_lo = a & _M32
    a_hi = a >> uint64(32)
    b_lo = b & _M32
    b_hi = b >> uint64(32)
    t = a_hi * b_lo + ((a_lo * b_lo) >> uint64(32))
    w1 = (t & _M32) + a_lo * b_hi
    return a_hi * b_hi + (t >> uint64(32)) + (w1 >> uint64(32))


@njit(cache=True, inline="always")
def _step(st):
    """state = state * MUL + inc (mod 2**128); st = [state_hi, state_lo, inc_hi, inc_lo]."""
    hi, lo = st[0], st[1]
    new_lo = lo * _PCG_MUL_LO
    new_hi = _mulhi64(lo, _PCG_MUL_LO) + lo * _PCG_MUL_HI + hi * _PCG_MUL_LO
    lo2 = new_lo + st[3]
    carry = uint64(1) if lo2 < new_lo else uint64(0)
    st[0] = new_hi + st[2] + carry
    st[1] = lo2


@njit(cache=True)
def _pcg64_from(w):
    """PCG64 state as NumPy seeds it from the SeedSequence words ``w`` (generate_state(4, uint64))."""
    st = np.zeros(4, dtype=np.uint64)
    # inc = (initseq << 1) | 1 with initseq = (w[2] << 64) | w[3]
    st[2] = (w[2] << uint64(1)) | (w[3] >> uint64(63))
    st[3] = (w[3] << uint64(1)) | uint64(1)
    _step(st)
    lo = st[1] + w[1]
    carry = uint64(1) if lo < st[1] else uint64(0)
    st[0] = st[0] + w[0] + carry
    st[1] = lo
    _step(st)
    return st


@njit(cache=True)
def pcg64_seeded(seed, run_id):
    """PCG64 state as NumPy seeds it from the child SeedSequence of ``run_id``."""
    return _pcg64_from(child_state(seed, run_id))


@njit(cache=True)
def pcg64_keyed(root, k0, k1):
    """PCG64 state of ``Generator(PCG64(SeedSequence(seed, spawn_key=(k0, k1))))``, ``root =
    entropy_words(seed)``: the two-word streams of :mod:`gridnav.streams` (environment worlds)."""
    return _pcg64_from(key_state(root, k0, k1))


@njit(cache=True)
def fill_random(st, out):
    """Fill ``out`` with doubles in [0, 1), exactly as ``Generator.random`` draws them."""
    for i in range(out.shape[0]):
        _step(st)
        x = st[0] ^ st[1]
        rot = st[0] >> uint64(58)
        v = (x >> rot) | (x << ((uint64(64) - rot) & uint64(63)))
        out[i] = float(v >> uint64(11)) * (1.0 / 9007199254740992.0)
