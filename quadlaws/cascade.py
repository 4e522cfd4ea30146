"""Eq. (4): the virtual inputs u_x, u_y of the position controllers to the attitude references phi_d, theta_d.

u_x = cos(phi) sin(theta) cos(psi) + sin(phi) sin(psi) and u_y = cos(phi) sin(theta) sin(psi) - sin(phi) cos(psi)
(the thrust direction of Eq. 1) are inverted with the yaw x5d. The paper uses the *desired* yaw (default); the
*measured* yaw is the other reading (readings #16). The arcsin arguments are clipped to [-1, 1] (readings #11) and the
clips are counted by the caller.
"""

from __future__ import annotations

import math

from quadrotor.jit import borrowing_kernel

YAW_FOR_INVERSION = ("desired", "measured")


@borrowing_kernel
def attitude_reference(ux: float, uy: float, psi: float) -> tuple[float, float, int]:
    """Return (phi_d, theta_d, number of arcsin arguments that had to be clipped)."""
    clips = 0
    a = ux * math.sin(psi) - uy * math.cos(psi)
    if a > 1.0 or a < -1.0:
        clips += 1
        a = 1.0 if a > 1.0 else -1.0
    phi_d = math.asin(a)
    b = (ux * math.cos(psi) + uy * math.sin(psi)) / math.cos(phi_d) if math.cos(phi_d) > 1e-9 else 2.0 * ux
    if b > 1.0 or b < -1.0:
        clips += 1
        b = 1.0 if b > 1.0 else -1.0
    return phi_d, math.asin(b), clips
