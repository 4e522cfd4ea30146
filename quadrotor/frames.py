"""Frame conversions, all in one place (docs/design.md, "Frames").

The paper's world frame is taken as ENU (x east, y north, z up) and its body frame as FLU (x forward, y left,
z up); attitude is ZYX Euler angles (phi roll, theta pitch, psi yaw) of FLU in ENU. MAVLink uses NED (world)
and FRD (body). Attitude rates in MAVLink are body rates (p, q, r); the paper's states are Euler-angle rates:
the conversions below are the exact kinematic relations, not small-angle approximations.
"""

from __future__ import annotations

import math

import numpy as np

from quadrotor.jit import borrowing_kernel

# ENU <-> NED swaps x and y and negates z; FLU <-> FRD negates y and z. Both are their own inverse.
_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLU_FRD = np.diag([1.0, -1.0, -1.0])


@borrowing_kernel
def wrap_pi(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    w = a + math.pi
    # % only when w is outside [0, 2 pi), where it would not return w itself: the same result, without an fmod call
    # in the common case (the yaw error of every control period).
    if not 0.0 <= w < 2.0 * math.pi:
        w = w % (2.0 * math.pi)
    if w == 0.0:
        w = 2.0 * math.pi
    return w - math.pi


def rotation_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi): body vectors to world vectors. Its third column is Eq. (1)'s thrust axis."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
        [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
        [-st, ct * sf, ct * cf],
    ])


@borrowing_kernel
def euler_enu_to_ned(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Euler angles of FLU-in-ENU to those of FRD-in-NED: (phi, -theta, pi/2 - psi), yaw wrapped.

    Exact: R_ned_frd = T R_enu_flu S with T, S the axis permutations above; the tests check it on matrices.
    """
    return phi, -theta, wrap_pi(math.pi / 2.0 - psi)


@borrowing_kernel
def euler_ned_to_enu(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    return roll, -pitch, wrap_pi(math.pi / 2.0 - yaw)


def rotation_enu_to_ned(r_enu_flu: np.ndarray) -> np.ndarray:
    return _ENU_NED @ r_enu_flu @ _FLU_FRD


@borrowing_kernel
def body_rates_from_euler_rates(phi: float, theta: float, dphi: float, dtheta: float,
                                dpsi: float) -> tuple[float, float, float]:
    """(p, q, r) in the body frame from ZYX Euler-angle rates (same handedness, e.g. FLU from ENU angles)."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    p = dphi - st * dpsi
    q = cf * dtheta + sf * ct * dpsi
    r = -sf * dtheta + cf * ct * dpsi
    return p, q, r


@borrowing_kernel
def euler_rates_from_body_rates(phi: float, theta: float, p: float, q: float,
                                r: float) -> tuple[float, float, float]:
    """Inverse of :func:`body_rates_from_euler_rates`; singular at theta = +-pi/2 (as the paper's Eq. 4 is)."""
    sf, cf = math.sin(phi), math.cos(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    dphi = p + (q * sf + r * cf) * tt
    dtheta = q * cf - r * sf
    dpsi = (q * sf + r * cf) / ct
    return dphi, dtheta, dpsi


@borrowing_kernel
def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the ZYX rotation, the convention of MAVLink's attitude quaternions."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


@borrowing_kernel
def euler_from_quaternion(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
