"""The plus-frame mixer of Eq. (2), u = M w2, and its inverse, w2 = M^-1 u.

Motor positions in the body FLU frame that Eq. (2) implies: M1 front (+x), M2 right (-y), M3 rear (-x),
M4 left (+y); M1 and M3 spin counter-clockwise, M2 and M4 clockwise (the paper's Fig. 1).
"""

from __future__ import annotations

import math

import numpy as np

from quadrotor.airframe import Airframe
from quadrotor.jit import inline_kernel


def mixer_matrix(af: Airframe) -> np.ndarray:
    """Eq. (2): [F, tau_phi, tau_theta, tau_psi]^T = M [w1^2, w2^2, w3^2, w4^2]^T."""
    b, d, lb = af.b, af.d, af.l * af.b
    return np.array([
        [b, b, b, b],
        [0.0, -lb, 0.0, lb],
        [-lb, 0.0, lb, 0.0],
        [d, -d, d, -d],
    ])


def inverse_mixer_matrix(af: Airframe) -> np.ndarray:
    """M^-1 in closed form (exact, no numerical inversion), so forward and inverse agree to round-off."""
    b, d, lb = af.b, af.d, af.l * af.b
    qb, hlb, qd = 1.0 / (4.0 * b), 1.0 / (2.0 * lb), 1.0 / (4.0 * d)
    return np.array([
        [qb, 0.0, -hlb, qd],
        [qb, -hlb, 0.0, -qd],
        [qb, 0.0, hlb, qd],
        [qb, hlb, 0.0, -qd],
    ])


@inline_kernel
def apply4(mat: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out = mat @ v for a 4x4 matrix, with a fixed summation order (deterministic, no BLAS)."""
    for i in range(4):
        out[i] = mat[i, 0] * v[0] + mat[i, 1] * v[1] + mat[i, 2] * v[2] + mat[i, 3] * v[3]


@inline_kernel
def rotor_imbalance(w2: np.ndarray) -> float:
    """Omega_r = w1 - w2 + w3 - w4 from the squared speeds (Section 2, below Eq. 1)."""
    return (math.sqrt(max(w2[0], 0.0)) - math.sqrt(max(w2[1], 0.0))
            + math.sqrt(max(w2[2], 0.0)) - math.sqrt(max(w2[3], 0.0)))
