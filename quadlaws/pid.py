"""The PID of one channel, Eq. (8): u = kP e + kI integral(e) + kD e', with e = reference - state.

The derivative acts on e' = y_d' - y' built from the measured rate (no derivative kick). The integral is a plain
forward-Euler sum with no anti-windup, as the classical PID the paper compares against.
"""

from __future__ import annotations

from quadrotor.jit import borrowing_kernel


@borrowing_kernel
def pid_channel(e: float, de: float, integral: float, kp: float, ki: float, kd: float,
                dt: float) -> tuple[float, float]:
    """Return (u, integral_next)."""
    integral = integral + e * dt
    return kp * e + ki * integral + kd * de, integral
