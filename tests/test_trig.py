"""quadrotor.trig.sin_cos against glibc's sin and cos: the accuracy the docs state, the same bits compiled and
interpreted, and the quadrant bookkeeping at the multiples of pi/2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadrotor.jit import JIT_ENABLED
from quadrotor.trig import sin_cos


def _ulps(ours: np.ndarray, libm: np.ndarray) -> np.ndarray:
    """|ours - libm| in units in the last place of libm's value (the spacing at 1e-300 for an exact zero)."""
    return np.abs(ours - libm) / np.spacing(np.maximum(np.abs(libm), 1e-300))


def _both(xs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    pairs = np.array([sin_cos(float(x)) for x in xs])
    return pairs[:, 0], pairs[:, 1], np.sin(xs), np.cos(xs)


@pytest.mark.parametrize(("bound", "max_ulp"), [(0.8, 1.0), (400.0, 1.0), (1e5, 2.0)])
def test_within_the_stated_ulps_of_libm(bound, max_ulp):
    rng = np.random.default_rng(11)
    xs = rng.uniform(-bound, bound, 40_000)
    s, c, s_ref, c_ref = _both(xs)
    assert _ulps(s, s_ref).max() <= max_ulp
    assert _ulps(c, c_ref).max() <= max_ulp
    if bound <= 1.0:  # the attitude angles of a flight: almost always the very bits of libm
        assert np.mean((s == s_ref) & (c == c_ref)) > 0.9


def test_exact_where_the_answer_is_exact_and_the_quadrants_turn():
    assert sin_cos(0.0) == (0.0, 1.0)
    s, c = sin_cos(-0.0)
    assert s == 0.0 and math.copysign(1.0, s) == -1.0 and c == 1.0  # sin(-0) = -0, as libm
    for k in range(-8, 9):  # on each side of every multiple of pi/2 the reduction picks a neighbouring quadrant
        at = k * math.pi / 2
        for x in (at, math.nextafter(at, math.inf), math.nextafter(at, -math.inf)):
            s, c = sin_cos(x)
            assert abs(s - math.sin(x)) <= 1e-15 and abs(c - math.cos(x)) <= 1e-15, x
    tiny = 1e-300
    assert sin_cos(tiny) == (tiny, 1.0)


@pytest.mark.skipif(not JIT_ENABLED, reason="QUADFTC_JIT=0: nothing is compiled, so nothing to compare")
def test_compiled_and_interpreted_give_the_same_bits():
    rng = np.random.default_rng(3)
    xs = np.concatenate([rng.uniform(-4.0, 4.0, 3000), rng.uniform(-1e4, 1e4, 1000)])
    compiled = np.array([sin_cos(float(x)) for x in xs])
    interpreted = np.array([sin_cos.py_func(float(x)) for x in xs])
    assert np.array_equal(compiled.view(np.int64), interpreted.view(np.int64))
