"""The quadrotor model of Eq. (1), written as the first-order system of Eq. (3) with Table 1's coefficients.

State order is the paper's: X = [phi, dphi, theta, dtheta, psi, dpsi, x, dx, y, dy, z, dz] (world ENU, z up;
Euler angles ZYX of the body FLU frame). Input u = [F, tau_phi, tau_theta, tau_psi].
"""

from __future__ import annotations

import numpy as np

from quadrotor.airframe import Airframe
from quadrotor.jit import inline_kernel
from quadrotor.trig import sin_cos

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
def derivatives_at(x: np.ndarray, xo: int, u: np.ndarray, uo: int, omega_r: float, p: np.ndarray, po: int,
                   air: np.ndarray, ao: int, out: np.ndarray, oo: int, w: int) -> None:
    """Eq. (3) (equivalently Eq. 1): write dX/dt into ``out`` for one vehicle of flat arrays that may hold ``w``
    vehicles side by side (structure of arrays): its element j of ``x`` is ``x[xo + j * w]``, and so for ``u``,
    ``p``, ``air`` and ``out`` with their own offsets. Offsets 0 and w = 1 are one vehicle's own arrays
    (:func:`derivatives`); the batch calls it in a loop over the lanes of a block, which the compiler vectorises
    (quadrotor.physics.advance_block), and each lane gets the bits one vehicle would.

    ``omega_r`` is Omega_r = w1 - w2 + w3 - w4 (rotor speeds, the paper's units), the gyroscopic term. ``air`` is
    the wind's ENU velocity (quadrotor.wind): the translational drag acts on the velocity relative to the air, so
    zero wind is Eq. (1) exactly (x' - 0.0 is x', bit for bit). The sines and cosines are quadrotor.trig's.
    """
    dphi = x[xo + 1 * w]
    dtheta = x[xo + 3 * w]
    dpsi = x[xo + 5 * w]
    drag_abs = p[po + P_DRAG_ABS * w]
    out[oo] = dphi
    out[oo + 1 * w] = (p[po + P_H1 * w] * dtheta * dpsi - p[po + P_JR_IX * w] * omega_r * dtheta
                       + p[po + P_H3 * w] * rotational_drag(dphi, drag_abs) + p[po + P_HB1 * w] * u[uo + 1 * w])
    out[oo + 2 * w] = dtheta
    out[oo + 3 * w] = (p[po + P_H4 * w] * dphi * dpsi + p[po + P_JR_IY * w] * omega_r * dphi
                       + p[po + P_H6 * w] * rotational_drag(dtheta, drag_abs) + p[po + P_HB2 * w] * u[uo + 2 * w])
    out[oo + 4 * w] = dpsi
    out[oo + 5 * w] = (p[po + P_H7 * w] * dphi * dtheta + p[po + P_H8 * w] * rotational_drag(dpsi, drag_abs)
                       + p[po + P_HB3 * w] * u[uo + 3 * w])
    sphi, cphi = sin_cos(x[xo])
    sth, cth = sin_cos(x[xo + 2 * w])
    spsi, cpsi = sin_cos(x[xo + 4 * w])
    f_m = u[uo] / p[po + P_M * w]
    out[oo + 6 * w] = x[xo + 7 * w]
    out[oo + 7 * w] = (p[po + P_H9 * w] * (x[xo + 7 * w] - air[ao]) + (cphi * sth * cpsi + sphi * spsi) * f_m)
    out[oo + 8 * w] = x[xo + 9 * w]
    out[oo + 9 * w] = (p[po + P_H10 * w] * (x[xo + 9 * w] - air[ao + 1 * w])
                       + (cphi * sth * spsi - sphi * cpsi) * f_m)
    out[oo + 10 * w] = x[xo + 11 * w]
    out[oo + 11 * w] = p[po + P_H11 * w] * (x[xo + 11 * w] - air[ao + 2 * w]) - p[po + P_G * w] + cphi * cth * f_m


@inline_kernel
def derivatives(x: np.ndarray, u: np.ndarray, omega_r: float, p: np.ndarray, air: np.ndarray,
                out: np.ndarray) -> None:
    """Eq. (3) for one vehicle: :func:`derivatives_at` on its own arrays."""
    derivatives_at(x, 0, u, 0, omega_r, p, 0, air, 0, out, 0, 1)


def derivatives_of(x: np.ndarray, u: np.ndarray, omega_r: float, af: Airframe,
                   air: np.ndarray | None = None) -> np.ndarray:
    """Convenience wrapper for tests and notebooks: dX/dt as a new array."""
    out = np.zeros(N_STATE)
    wind = np.zeros(3) if air is None else np.asarray(air, dtype=float)
    derivatives(np.asarray(x, dtype=float), np.asarray(u, dtype=float), float(omega_r), model_params(af), wind, out)
    return out
