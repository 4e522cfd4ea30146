"""Constrained control allocation for the plus frame of Eq. (2): motor w^2 inside [0, cap_i], priorities thrust,
then roll and pitch, then yaw.

With S13 = w1 + w3, D13 = w3 - w1, S24 = w2 + w4, D24 = w4 - w2, Eq. (2) reads F = b (S13 + S24),
tau_phi = l b D24, tau_theta = l b D13, tau_psi = d (S13 - S24). For given D the pair sums are feasible in the
intervals S13 in [|D13|, U13(D13)], U13(D) = min(2 c1 + D, 2 c3 - D) (w1, w3 in [0, c1], [0, c3]), and likewise for
S24. The allocation is lexicographic and closed form:
1. thrust: S = F / b clipped to [0, sum of caps] (always met exactly when feasible);
2. roll/pitch: the point of the segment from a thrust-feasible D0 to the desired D that lies furthest towards it
   while S stays in [|D13| + |D24|, U13 + U24] (bisection; the feasible set is convex). D0 is the smallest step
   from 0 towards (c3 - c1, c4 - c2), the D with the largest reachable thrust; D0 = 0 unless thrust is near its
   maximum. When the desired D is feasible it is met exactly;
3. yaw: S13 as close as possible to (S + tau_psi / d) / 2 inside what 1 and 2 leave.
Every output lies in [0, cap_i] by construction (then clipped once more against round-off).
"""

from __future__ import annotations

import numpy as np

from quadrotor.jit import borrowing_kernel

ALLOC_THRUST, ALLOC_ROLL_PITCH, ALLOC_YAW = 1, 2, 4  # flags: which priority level could not be met
_BISECT = 40


@borrowing_kernel
def _upper(d: float, ca: float, cb: float) -> float:
    """Largest pair sum w_a + w_b with w_b - w_a = d, w_a in [0, ca], w_b in [0, cb]."""
    return min(2.0 * ca + d, 2.0 * cb - d)


@borrowing_kernel
def _feasible(d13: float, d24: float, s: float, c: np.ndarray) -> bool:
    if d13 < -c[0] or d13 > c[2] or d24 < -c[1] or d24 > c[3]:
        return False
    lo = abs(d13) + abs(d24)
    hi = _upper(d13, c[0], c[2]) + _upper(d24, c[1], c[3])
    return lo <= s * (1.0 + 1e-12) + 1e-12 and hi >= s * (1.0 - 1e-12) - 1e-12


@borrowing_kernel
def allocate(u: np.ndarray, caps: np.ndarray, b: float, lb: float, d: float, out: np.ndarray) -> int:
    """Motor w^2 for the desired u = [F, tau_phi, tau_theta, tau_psi] within [0, caps]; returns the flags.

    Negative or NaN caps are set to 0 in place."""
    flags = 0
    c = caps
    for i in range(4):
        if not (c[i] > 0.0):
            c[i] = 0.0
    s_max = c[0] + c[1] + c[2] + c[3]
    s = u[0] / b
    if not (s >= 0.0):  # also NaN
        s = 0.0
        flags |= ALLOC_THRUST
    if s > s_max:
        s = s_max
        flags |= ALLOC_THRUST
    # D0: thrust-feasible roll/pitch point closest to 0 along (c3 - c1, c4 - c2).
    e13 = c[2] - c[0]
    e24 = c[3] - c[1]
    lam = 0.0
    if _upper(0.0, c[0], c[2]) + _upper(0.0, c[1], c[3]) < s:
        # The reachable pair sums grow monotonically along lambda (e13, e24); at the smallest lambda that reaches
        # s, |D13| + |D24| <= U13 + U24 = s holds too, so that point is feasible.
        lo, hi = 0.0, 1.0
        for _ in range(_BISECT):
            mid = 0.5 * (lo + hi)
            if _upper(mid * e13, c[0], c[2]) + _upper(mid * e24, c[1], c[3]) >= s:
                hi = mid
            else:
                lo = mid
        lam = hi
    d13_0 = lam * e13
    d24_0 = lam * e24
    d13_d = u[2] / lb
    d24_d = u[1] / lb
    if not (np.isfinite(d13_d) and np.isfinite(d24_d)):
        d13_d, d24_d = d13_0, d24_0
    if _feasible(d13_d, d24_d, s, c):
        d13, d24 = d13_d, d24_d
    else:
        flags |= ALLOC_ROLL_PITCH
        lo, hi = 0.0, 1.0
        for _ in range(_BISECT):
            mid = 0.5 * (lo + hi)
            if _feasible(d13_0 + mid * (d13_d - d13_0), d24_0 + mid * (d24_d - d24_0), s, c):
                lo = mid
            else:
                hi = mid
        d13 = d13_0 + lo * (d13_d - d13_0)
        d24 = d24_0 + lo * (d24_d - d24_0)
    # Yaw: split S between the pairs.
    s13_lo = max(abs(d13), s - _upper(d24, c[1], c[3]))
    s13_hi = min(_upper(d13, c[0], c[2]), s - abs(d24))
    if s13_hi < s13_lo:  # round-off at the edge of feasibility
        s13_hi = s13_lo
    y = u[3] / d
    s13 = 0.5 * (s + y) if np.isfinite(y) else 0.5 * (s13_lo + s13_hi)
    if s13 < s13_lo:
        s13 = s13_lo
        flags |= ALLOC_YAW
    elif s13 > s13_hi:
        s13 = s13_hi
        flags |= ALLOC_YAW
    s24 = s - s13
    out[0] = 0.5 * (s13 - d13)
    out[2] = 0.5 * (s13 + d13)
    out[1] = 0.5 * (s24 - d24)
    out[3] = 0.5 * (s24 + d24)
    for i in range(4):
        v = out[i]
        out[i] = 0.0 if v < 0.0 else (c[i] if v > c[i] else v)
    return flags


@borrowing_kernel
def _extent(sign: float, axis: int, s: float, c: np.ndarray) -> float:
    """Largest |D| on one axis (13 = pitch pair, 24 = roll pair) in direction ``sign`` with the other axis at 0."""
    hi = c[2] + c[0] if axis == 0 else c[3] + c[1]
    if hi <= 0.0:
        return 0.0
    lo = 0.0
    if axis == 0 and not _feasible(0.0, 0.0, s, c):
        return 0.0
    if axis == 1 and not _feasible(0.0, 0.0, s, c):
        return 0.0
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        ok = _feasible(sign * mid, 0.0, s, c) if axis == 0 else _feasible(0.0, sign * mid, s, c)
        if ok:
            lo = mid
        else:
            hi = mid
    return lo


@borrowing_kernel
def symmetric_authority(caps: np.ndarray, s: float) -> tuple[float, float]:
    """(pitch, roll) pair differences |D13|, |D24| reachable in both directions at thrust sum ``s`` = F / b with
    the other axis at zero: the torque each axis can command without a bias (l b times these)."""
    p = min(_extent(1.0, 0, s, caps), _extent(-1.0, 0, s, caps))
    r = min(_extent(1.0, 1, s, caps), _extent(-1.0, 1, s, caps))
    return p, r
