"""Sine and cosine of the attitude angles, computed by the project itself rather than by the C library.

Why our own: the equations of motion take the sine and cosine of the three Euler angles at every Runge-Kutta
stage (twelve pairs a physics step), and the batch of flights (``quadftc.lab.batch``) integrates many vehicles
side by side with the vehicles innermost, so that the compiler turns each line of Eq. (3) into one vector
instruction for four or eight vehicles. A call into libm stops that: it is scalar. This function is plain
arithmetic (no calls, no tables, no branches the compiler cannot turn into selects), so the same source line
serves one vehicle (sitl_plant, simulate) and a vector of them (the batch), and both give the same bits.

The method is the classic one of fdlibm (Sun Microsystems, 1993; FreeBSD's msun today): a Cody-Waite reduction
by pi/2 split in three parts, then fdlibm's minimax polynomials ``__kernel_sin`` (degree 13) and ``__kernel_cos``
(degree 14) on [-pi/4, pi/4], and the quadrant's sign and swap. Accuracy against glibc's ``sin``/``cos``
(correctly rounded in practice): within 1 ulp for |x| <= 400 rad and 2 ulp up to 1e5 rad, and the very same
bits for over 90 % of attitude angles, checked by ``tests/test_trig.py``; the attitude angles of a flight stay far
inside that (yaw, the one that can grow, turns at most a few hundred radians in a flight). Beyond 2^19 pi/2 (about
8e5 rad) the reduction loses accuracy gradually; nothing fails.
"""

from __future__ import annotations

import math

from quadrotor.jit import inline_kernel

# pi/2 in three parts of 33 significant bits: n * PIO2_1 and n * PIO2_2 are exact for |n| < 2^20 (fdlibm e_rem_pio2)
PIO2_1 = 1.57079632673412561417e00
PIO2_2 = 6.07710050630396597660e-11
PIO2_3 = 2.02226624871116645580e-21
TWO_OVER_PI = 6.36619772367581382433e-01

# fdlibm k_sin.c: sin(r) ~ r + r^3 (S1 + r^2 S2 + ... + r^10 S6) on |r| <= pi/4, error below 2^-58
S1 = -1.66666666666666324348e-01
S2 = 8.33333333332248946124e-03
S3 = -1.98412698298579493134e-04
S4 = 2.75573137070700676789e-06
S5 = -2.50507602534068634195e-08
S6 = 1.58969099521155010221e-10
# fdlibm k_cos.c (FreeBSD's revision): cos(r) ~ 1 - r^2/2 + r^4 (C1 + ... + r^10 C6), error below 2^-58
C1 = 4.16666666666666019037e-02
C2 = -1.38888888888741095749e-03
C3 = 2.48015872894767294178e-05
C4 = -2.75573143513906633035e-07
C5 = 2.08757232129817482790e-09
C6 = -1.13596475577881948265e-11


@inline_kernel
def sin_cos(x: float) -> tuple[float, float]:
    """(sin x, cos x), each within 1 ulp of glibc's for |x| <= 400 (2 ulp to 1e5); the same bits compiled or
    interpreted, scalar or vectorised."""
    n = math.floor(x * TWO_OVER_PI + 0.5)  # the nearest multiple of pi/2 (a float: no int conversion)
    r = ((x - n * PIO2_1) - n * PIO2_2) - n * PIO2_3
    z = r * r
    v = z * r
    s = r + v * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))))
    if z == 0.0:  # r = -0.0 (or below 1e-154): sin is r itself, sign of zero included, as libm's
        s = r
    w = z * z
    cr = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6))
    hz = 0.5 * z
    one_hz = 1.0 - hz
    c = one_hz + (((1.0 - one_hz) - hz) + z * cr)
    q = n - 4.0 * math.floor(n * 0.25)  # the quadrant, 0..3
    if q == 0.0:
        return s, c
    if q == 1.0:
        return c, -s
    if q == 2.0:
        return -s, -c
    return -c, s
