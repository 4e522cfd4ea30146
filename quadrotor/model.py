"""The quadrotor model of Eq. (1), written as the first-order system of Eq. (3) with Table 1's coefficients.

State order is the paper's: X = [phi, dphi, theta, dtheta, psi, dpsi, x, dx, y, dy, z, dz] (world ENU, z up;
Euler angles ZYX of the body FLU frame). Input u = [F, tau_phi, tau_theta, tau_psi].
"""

from __future__ import annotations

import math

import numpy as np

from quadrotor.airframe import Airframe
from quadrotor.jit import inline_kernel

PHI, DPHI, THETA, DTHETA, PSI, DPSI, X, DX, Y, DY, Z, DZ = range(12)
N_STATE = 12
POSITION = (X, Y, Z)
VELOCITY = (DX, DY, DZ)

# Layout of the float64 parameter vector that kernels take (numba wants arrays, not objects).
(P_H1, P_H3, P_H4, P_H6, P_H7, P_H8, P_H9, P_H10, P_H11, P_HB1, P_HB2, P_HB3, P_JR_IX, P_JR_IY, P_M, P_G,
 P_DRAG_ABS) = range(17)
N_PARAMS = 17


def model_params(af: Airframe) -> np.ndarray:
    """Table 1's coefficients for ``af`` as the kernels' parameter vector.

    h2 = -Omega_r Jr/Ix and h5 = Omega_r Jr/Iy depend on the rotor speeds, so the vector holds Jr/Ix and Jr/Iy.
    h7 is taken from Eq. (1), (Ix - Iy)/Iz (Euler's equation); Table 1 prints (Iy - Ix)/Iz. They differ only in
    sign and both vanish for the paper's symmetric frame (Ix = Iy).
    """
    p = np.zeros(N_PARAMS)
    p[P_H1] = (af.Iy - af.Iz) / af.Ix
    p[P_H3] = -af.kfax / af.Ix
    p[P_H4] = (af.Iz - af.Ix) / af.Iy
    p[P_H6] = -af.kfay / af.Iy
    p[P_H7] = (af.Ix - af.Iy) / af.Iz
    p[P_H8] = -af.kfaz / af.Iz
    p[P_H9] = -af.kx / af.m
    p[P_H10] = -af.ky / af.m
    p[P_H11] = -af.kz / af.m
    p[P_HB1] = 1.0 / af.Ix
    p[P_HB2] = 1.0 / af.Iy
    p[P_HB3] = 1.0 / af.Iz
    p[P_JR_IX] = af.Jr / af.Ix
    p[P_JR_IY] = af.Jr / af.Iy
    p[P_M] = af.m
    p[P_G] = af.g
    p[P_DRAG_ABS] = 1.0 if af.drag == "abs" else 0.0
    return p


@inline_kernel
def rotational_drag(rate: float, drag_abs: float) -> float:
    """The rate-squared factor of the rotational drag: rate^2 as printed (readings #13), or rate*|rate|."""
    if drag_abs != 0.0:
        return rate * abs(rate)
    return rate * rate


@inline_kernel
def derivatives(x: np.ndarray, u: np.ndarray, omega_r: float, p: np.ndarray, air: np.ndarray,
                out: np.ndarray) -> None:
    """Eq. (3) (equivalently Eq. 1): write dX/dt for one vehicle into ``out``.

    ``omega_r`` is Omega_r = w1 - w2 + w3 - w4 (rotor speeds, the paper's units), the gyroscopic term. ``air`` is
    the wind's ENU velocity (quadrotor.wind): the translational drag acts on the velocity relative to the air, so
    zero wind is Eq. (1) exactly (x' - 0.0 is x', bit for bit).
    """
    dphi = x[1]
    dtheta = x[3]
    dpsi = x[5]
    drag_abs = p[P_DRAG_ABS]
    out[0] = dphi
    out[1] = (p[P_H1] * dtheta * dpsi - p[P_JR_IX] * omega_r * dtheta
              + p[P_H3] * rotational_drag(dphi, drag_abs) + p[P_HB1] * u[1])
    out[2] = dtheta
    out[3] = (p[P_H4] * dphi * dpsi + p[P_JR_IY] * omega_r * dphi
              + p[P_H6] * rotational_drag(dtheta, drag_abs) + p[P_HB2] * u[2])
    out[4] = dpsi
    out[5] = p[P_H7] * dphi * dtheta + p[P_H8] * rotational_drag(dpsi, drag_abs) + p[P_HB3] * u[3]
    cphi = math.cos(x[0])
    sphi = math.sin(x[0])
    cth = math.cos(x[2])
    sth = math.sin(x[2])
    cpsi = math.cos(x[4])
    spsi = math.sin(x[4])
    f_m = u[0] / p[P_M]
    out[6] = x[7]
    out[7] = p[P_H9] * (x[7] - air[0]) + (cphi * sth * cpsi + sphi * spsi) * f_m
    out[8] = x[9]
    out[9] = p[P_H10] * (x[9] - air[1]) + (cphi * sth * spsi - sphi * cpsi) * f_m
    out[10] = x[11]
    out[11] = p[P_H11] * (x[11] - air[2]) - p[P_G] + cphi * cth * f_m


def derivatives_of(x: np.ndarray, u: np.ndarray, omega_r: float, af: Airframe,
                   air: np.ndarray | None = None) -> np.ndarray:
    """Convenience wrapper for tests and notebooks: dX/dt as a new array."""
    out = np.zeros(N_STATE)
    wind = np.zeros(3) if air is None else np.asarray(air, dtype=float)
    derivatives(np.asarray(x, dtype=float), np.asarray(u, dtype=float), float(omega_r), model_params(af), wind, out)
    return out
