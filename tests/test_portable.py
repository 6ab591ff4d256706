"""gridnav.portable: the float functions that give the same bits on every machine, checked
against 300-bit arithmetic (mpmath, an independent implementation) and against numpy, and run
once more in a process with numpy's AVX-512 kernels switched off."""

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import mpmath
import numpy as np
import pytest

from gridnav.dataset import DatasetConfig, generate_dataset
from gridnav.directions import DX, DY
from gridnav.portable import ATAN_HI, QUARTER_HI, TAN_SIXTEENTHS, TWO_PI, atan2_cw, bearings, norm
from gridnav.sensors import goal_features, ray_vectors
from gridnav.world import WorldConfig

pytestmark = pytest.mark.golden

ROOT = Path(__file__).resolve().parents[1]
NO_AVX512 = "AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR X86_V4"
"""numpy's AVX-512 dispatch targets, by their names before numpy 2.4 and since (X86_V4)."""

mpmath.mp.prec = 300


def exact_bearing(dx, dy):
    t = mpmath.atan2(mpmath.mpf(float(dx)), mpmath.mpf(float(dy)))
    return t + 2 * mpmath.pi if t < 0 else t


def ulps(got, exact) -> float:
    """|got - exact| in units of the last place of the exact value rounded to float64, the angles
    taken modulo 2 pi (a bearing within half an ulp of 2 pi is reported as 0)."""
    g = mpmath.mpf(float(got))
    err = min(abs(g - exact), abs(g + 2 * mpmath.pi - exact))
    return float(err / mpmath.mpf(np.spacing(float(exact))))


def test_bearing_of_cell_offsets_is_within_0_7_ulp_of_the_exact_value():
    r = np.arange(-40, 41)
    dx, dy = (a.ravel() for a in np.meshgrid(r, r))
    rng = np.random.default_rng(0)
    dx = np.concatenate([dx, rng.integers(-1000, 1001, 400)])
    dy = np.concatenate([dy, rng.integers(-1000, 1001, 400)])
    keep = (dx != 0) | (dy != 0)
    got = bearings(dx[keep], dy[keep])
    errors = [ulps(g, exact_bearing(x, y)) for g, x, y in zip(got, dx[keep], dy[keep])]
    assert max(errors) < 0.7
    assert np.mean(np.array(errors) <= 0.5) > 0.99  # correctly rounded almost everywhere


def test_bearing_of_any_floats_is_within_1_3_ulp():
    rng = np.random.default_rng(1)
    dx = rng.normal(size=3000) * rng.choice([1e-6, 1e-2, 1.0, 1e3, 1e8], 3000)
    dy = rng.normal(size=3000) * rng.choice([1e-6, 1e-2, 1.0, 1e3, 1e8], 3000)
    got = bearings(dx, dy)
    assert max(ulps(g, exact_bearing(x, y)) for g, x, y in zip(got, dx, dy)) < 1.3


def test_bearing_conventions_and_special_values():
    assert [atan2_cw(*v) for v in [(0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (0.0, 0.0)]] == [
        0.0, math.pi / 2, math.pi, 3 * math.pi / 2, 0.0]
    assert [atan2_cw(*v) for v in [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)]] == [
        math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4]
    assert math.isnan(atan2_cw(math.nan, 1.0)) and math.isnan(atan2_cw(1.0, math.inf))
    b = bearings(-1e-300, 1.0)  # just west of north: rounds to 2 pi, reported as 0
    assert b.shape == () and float(b) == 0.0
    assert bearings(np.zeros((2, 3)), 1.0).shape == (2, 3)
    got = bearings(np.arange(-5, 6)[:, None], np.arange(-5, 6)[None, :])
    assert np.all((got >= 0) & (got < TWO_PI))


NUMPY_ULPS = 4
"""How far numpy's float kernels may be from the exact value: its SIMD transcendental
functions promise 4 ulp (glibc's atan2 and hypot about 1); ours are within 0.7 (above)."""


def test_bearing_is_within_numpys_error_of_numpy():
    r = np.arange(-60, 61, dtype=np.float64)
    dx, dy = (a.ravel() for a in np.meshgrid(r, r))
    want = np.arctan2(dx, dy)
    want = np.where(want < 0, want + 2 * math.pi, want)
    got = bearings(dx, dy)
    assert np.all(np.abs(got - want) <= NUMPY_ULPS * np.spacing(np.maximum(want, np.spacing(0.0))))


def test_constants_are_the_correctly_rounded_values():
    assert ATAN_HI.tolist() == [float(mpmath.atan(mpmath.mpf(k) / 32)) for k in range(33)]
    assert QUARTER_HI.tolist() == [float(n * mpmath.pi / 2) for n in range(5)]
    assert TAN_SIXTEENTHS.tolist() == [float(mpmath.tan(m * mpmath.pi / 16)) for m in range(5)]
    assert TWO_PI == 2 * math.pi


def test_norm_of_integer_offsets_is_the_correctly_rounded_length():
    r = np.arange(-300, 301)
    dx, dy = (a.ravel() for a in np.meshgrid(r, r))
    got = norm(dx, dy)
    sample = np.random.default_rng(2).choice(len(dx), 2000, replace=False)
    assert all(float(got[i]) == float(mpmath.sqrt(int(dx[i]) ** 2 + int(dy[i]) ** 2)) for i in sample)
    hyp = np.hypot(dx, dy)
    assert np.all(np.abs(got - hyp) <= NUMPY_ULPS * np.spacing(hyp))


@pytest.mark.parametrize("n", [16, 32])
def test_ray_vectors_are_exact_and_symmetric(n):
    v = ray_vectors(n)
    assert set(np.abs(v).ravel().tolist()) <= set(TAN_SIXTEENTHS.tolist())
    assert np.array_equal(np.abs(v[: n // 4]), np.abs(v[n // 4: n // 2][:, ::-1]))  # NE quarter mirrors SE
    assert np.array_equal(v[n // 2:], -v[: n // 2])  # opposite rays
    angles = np.arange(n) * 2 * math.pi / n
    w = np.stack([np.sin(angles), np.cos(angles)], axis=1)
    assert np.allclose(v, w / np.abs(w).max(axis=1, keepdims=True), rtol=0, atol=1e-15)
    assert np.array_equal(v[:: n // 8], np.stack([DX, DY], axis=1))


def test_dataset_goal_features_against_an_independent_recomputation():
    """Each run's goal is its last row's cell plus the last action; the columns then equal
    sqrt(dx^2 + dy^2) exactly and lie within numpy's error of its hypot and arctan2."""
    df = generate_dataset(DatasetConfig(runs=300, world=WorldConfig(wall_count=3)))
    last = df.groupby("run_id").tail(1)
    goal = {r: (x + DX[a], y + DY[a]) for r, x, y, a in
            zip(last["run_id"], last["position_x"], last["position_y"], last["action"])}
    gx = np.array([goal[r][0] for r in df["run_id"]], dtype=np.float64)
    gy = np.array([goal[r][1] for r in df["run_id"]], dtype=np.float64)
    dx, dy = gx - df["position_x"].to_numpy(), gy - df["position_y"].to_numpy()
    dist, direction = df["distance_to_goal"].to_numpy(), df["goal_direction"].to_numpy()
    assert np.array_equal(dist, np.sqrt(dx * dx + dy * dy))
    assert np.all(np.abs(dist - np.hypot(dx, dy)) <= NUMPY_ULPS * np.spacing(dist))
    want = np.arctan2(dx, dy) % (2 * math.pi)
    assert np.all(np.abs(direction - want) <= NUMPY_ULPS * np.spacing(want))
    assert np.array_equal(np.stack(goal_features(df["position_x"], df["position_y"], gx, gy)), np.stack([dist, direction]))


def _figures() -> str:
    r = np.arange(-40, 41)
    dx, dy = (a.ravel() for a in np.meshgrid(r, r))
    df = generate_dataset(DatasetConfig(runs=100, world=WorldConfig(wall_count=3)))
    parts = [bearings(dx, dy), norm(dx, dy), ray_vectors(16), ray_vectors(32),
             df["goal_direction"].to_numpy(), df["distance_to_goal"].to_numpy()]
    return hashlib.sha256(b"".join(np.ascontiguousarray(p).tobytes() for p in parts)).hexdigest()


def test_the_same_bits_with_numpys_avx512_kernels_switched_off():
    code = "import sys; sys.path.insert(0, 'tests'); import test_portable as t; print(t._figures())"
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": NO_AVX512, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == _figures()


def test_ci_runs_the_golden_tests_with_the_same_variable():
    assert f'NPY_DISABLE_CPU_FEATURES="{NO_AVX512}"' in (ROOT / ".ci" / "run").read_text()
