"""The paper's actuator position and rate saturation filter, the output stage shared by every controller.

Section 4: u_sat' = -tau u_sat + tau u, with |F| <= 2mg, |tau_phi,theta| <= mg, |tau_psi| <= 2 d [w^2]max,
|F'| <= 20 Fmax, |tau_phi,theta'| <= 10 mg, |tau_psi'| <= 60 d [w^2]max. The bandwidth tau is not given (readings #3):
50 1/s by default. The position limits act on the command, the rate limits on u_sat' (readings #3); F is also kept
>= 0 (rotors only push). Discretised exactly over one control period (the first-order step with factor
1 - exp(-tau dt)), then rate-clipped; both keep u_sat inside its limits for any input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadrotor.airframe import Airframe
from quadrotor.jit import borrowing_kernel


@dataclass(frozen=True)
class ActuatorLimits:
    lo: tuple[float, float, float, float]
    hi: tuple[float, float, float, float]
    rate: tuple[float, float, float, float]
    tau: float = 50.0

    @classmethod
    def paper(cls, af: Airframe, tau: float = 50.0) -> ActuatorLimits:
        mg = af.m * af.g
        f_max = 2.0 * mg
        tpsi = 2.0 * af.d * af.w2_max
        if not (math.isfinite(tau) and tau > 0.0):
            raise ValueError(f"filter bandwidth tau = {tau!r} 1/s must be > 0")
        return cls(lo=(0.0, -mg, -mg, -tpsi), hi=(f_max, mg, mg, tpsi),
                   rate=(20.0 * f_max, 10.0 * mg, 10.0 * mg, 60.0 * af.d * af.w2_max), tau=tau)

    def vector(self) -> np.ndarray:
        """[lo(4), hi(4), rate(4), tau] for the kernels."""
        return np.array([*self.lo, *self.hi, *self.rate, self.tau])

    def as_dict(self) -> dict[str, object]:
        return {"lo": list(self.lo), "hi": list(self.hi), "rate": list(self.rate), "tau": self.tau}


@borrowing_kernel
def saturation_filter(u_cmd: np.ndarray, u_sat: np.ndarray, lim: np.ndarray, dt: float) -> None:
    """Advance the filter state ``u_sat`` (in place) by one control period towards the command ``u_cmd``."""
    alpha = 1.0 - np.exp(-lim[12] * dt)
    for i in range(4):
        c = u_cmd[i]
        if not np.isfinite(c):
            c = u_sat[i]  # a controller that produced nonsense does not move the actuators
        lo = lim[i]
        hi = lim[4 + i]
        if c < lo:
            c = lo
        elif c > hi:
            c = hi
        step = alpha * (c - u_sat[i])
        max_step = lim[8 + i] * dt
        if step > max_step:
            step = max_step
        elif step < -max_step:
            step = -max_step
        v = u_sat[i] + step
        u_sat[i] = lo if v < lo else (hi if v > hi else v)
