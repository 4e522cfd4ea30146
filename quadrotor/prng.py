"""Counter-based random numbers for the world: a draw is a pure function of (seed, stream, counter).

Every random quantity of a flight (turbulence, state-estimate noise, intermittent faults) is drawn from here with
the control step (or a time slot) as the counter and a fixed stream number per quantity. No generator state is
carried between calls, so the in-process loop, the batch and the plant daemon draw the very same numbers whatever
else they compute, in whatever order, and a resent state or a restarted count cannot shift a sequence.

The hash is Chris Wellons' ``lowbias32`` (an integer finaliser with measured bias 0.17, "Prospecting for hash
functions", 2018), chained over the 32-bit words of seed, stream and counter. Multiplications are done on 16-bit
halves so every intermediate stays below 2**49: plain Python integers (``QUADFTC_JIT=0``) and numba's int64 give
the same bits without relying on overflow. A normal draw is the inverse normal CDF of such a uniform.
"""

from __future__ import annotations

import math

from quadrotor.jit import inline_kernel


@inline_kernel
def _mul32(x: int, c: int) -> int:
    """(x * c) mod 2**32 for x, c < 2**32, without an intermediate above 2**49."""
    lo = x * (c & 0xFFFF)
    hi = ((x * (c >> 16)) & 0xFFFF) << 16
    return (lo + hi) & 0xFFFFFFFF


@inline_kernel
def lowbias32(x: int) -> int:
    x = x & 0xFFFFFFFF
    x ^= x >> 16
    x = _mul32(x, 0x7FEB352D)
    x ^= x >> 15
    x = _mul32(x, 0x846CA68B)
    x ^= x >> 16
    return x


@inline_kernel
def hash_u32(seed: int, stream: int, counter: int) -> int:
    """A 32-bit hash of the three non-negative integers (counter up to 2**53). The high words of seed and counter
    are hashed in only when non-zero: three rounds, not five, for the usual small seeds and counters."""
    # each word enters with its own odd constant (fractional digits of the golden ratio, of sqrt 2, ...), so that
    # zeros do not hash to zero and equal words in different places do not cancel
    h = lowbias32((seed & 0xFFFFFFFF) ^ 0x9E3779B9)
    if seed >> 32:
        h = lowbias32(h ^ ((seed >> 32) & 0xFFFFFFFF) ^ 0x6A09E667)
    h = lowbias32(h ^ (stream & 0xFFFFFFFF) ^ 0xBB67AE85)
    h = lowbias32(h ^ (counter & 0xFFFFFFFF) ^ 0x3C6EF372)
    if counter >> 32:
        h = lowbias32(h ^ ((counter >> 32) & 0xFFFFFFFF) ^ 0xA54FF53A)
    return h


@inline_kernel
def uniform(seed: float, stream: int, counter: int) -> float:
    """A uniform draw in (0, 1). ``seed`` is a float holding a whole number (the kernels' vectors are float64)."""
    return (hash_u32(int(seed), stream, counter) + 0.5) * (1.0 / 4294967296.0)


# P. J. Acklam's rational approximation of the inverse normal CDF (2003; relative error below 1.15e-9): no
# trigonometry and, in the central 95 % of draws, no logarithm, so a normal costs a third of a Box-Muller one.
_A = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02, 1.383577518672690e+02,
      -3.066479806614716e+01, 2.506628277459239e+00)
_B = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02, 6.680131188771972e+01,
      -1.328068155288572e+01)
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00, -2.549732539343734e+00,
      4.374664141464968e+00, 2.938163982698783e+00)
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00)
_P_LOW = 0.02425


@inline_kernel
def inverse_normal_cdf(p: float) -> float:
    """x with Phi(x) = p, for p in (0, 1)."""
    if _P_LOW <= p <= 1.0 - _P_LOW:
        q = p - 0.5
        r = q * q
        return ((((((_A[0] * r + _A[1]) * r + _A[2]) * r + _A[3]) * r + _A[4]) * r + _A[5]) * q
                / (((((_B[0] * r + _B[1]) * r + _B[2]) * r + _B[3]) * r + _B[4]) * r + 1.0))
    sign = 1.0
    if p > 0.5:
        p = 1.0 - p
        sign = -1.0
    q = math.sqrt(-2.0 * math.log(p))
    return sign * ((((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C[4]) * q + _C[5])
                   / ((((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0))


@inline_kernel
def normal_pair(seed: float, stream: int, counter: int) -> tuple[float, float]:
    """Two independent standard normal draws (sub-streams 2 stream and 2 stream + 1)."""
    return (inverse_normal_cdf(uniform(seed, 2 * stream, counter)),
            inverse_normal_cdf(uniform(seed, 2 * stream + 1, counter)))


@inline_kernel
def normal(seed: float, stream: int, counter: int) -> float:
    """One standard normal draw (the first of :func:`normal_pair`)."""
    return inverse_normal_cdf(uniform(seed, 2 * stream, counter))
