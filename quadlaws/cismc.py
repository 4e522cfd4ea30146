"""The Conditional Integrator Sliding Mode Controller of one channel (Seshagiri & Khalil 2005), Eqs. (5)-(7).

For a channel of relative degree 2, y'' = f0 + g0 u, with errors e1 = y - y_d and e2 = y' - y_d':
  s = k0 sigma + k1 e1 + e2                              (5)
  sigma' = -k0 sigma + mu sat(s / mu)                    (6)
  u = g0^-1 [ -(k0 sigma' + k1 e2 + f0 - y_d'') + v ],  v = -K sat(s / mu)   (7)
so that s' = v. The "f" of Eq. (7) is the whole known part of s' (readings #10), not only the plant drift.
Errors are state - reference in every channel and K enters as |K| (readings #9). The conditional integrator acts as
an integrator only inside the boundary layer |s| < mu; outside it sigma settles to +-mu/k0 (no wind-up).
sigma is advanced by forward Euler over the control period.
"""

from __future__ import annotations

from quadrotor.jit import borrowing_kernel


@borrowing_kernel
def sat(v: float) -> float:
    return -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


@borrowing_kernel
def cismc_channel(e1: float, e2: float, known: float, g0: float, sigma: float, k0: float, k1: float, K: float,
                  mu: float, dt: float) -> tuple[float, float]:
    """Return (u, sigma_next). ``known`` = f0 - y_d'' (the known part of y'' minus the reference's)."""
    s = k0 * sigma + k1 * e1 + e2
    ss = sat(s / mu)
    dsigma = -k0 * sigma + mu * ss
    v = -abs(K) * ss
    u = (-(k0 * dsigma + k1 * e2 + known) + v) / g0
    return u, sigma + dt * dsigma
