"""Motor dynamics: the rotor speed follows its command with a first-order lag and a slew-rate limit.

The paper's motors respond at once (the saturation filter of the companion is the only lag). A real motor and
propeller spin up with a time constant of tens of milliseconds (20-50 ms for small quadrotor motors, e.g. RotorS'
``timeConstantUp`` 0.0125 s and ``timeConstantDown`` 0.025 s), and the ESC limits how fast the speed may change.
Here the lag acts on the speed w (not on w^2), exactly discretised with the target held over each physics
substep, w' = w_t + (w - w_t) exp(-h / tau), and the change per substep is limited to ``rate_limit`` x w_max x h.
The target is what the motor limits and the faults leave of the command (:mod:`quadrotor.fault`). Off (tau = 0,
no rate limit) by default: then the applied speed is the target, bit for bit as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadrotor.jit import borrowing_kernel

# Parameter vector: [on, exp(-h/tau), max change of w per substep (0: none)].
MP_ON, MP_DECAY, MP_MAX_STEP = range(3)
N_MOTOR = 3


class MotorError(ValueError):
    pass


@dataclass(frozen=True)
class MotorDynamics:
    tau_s: float = 0.0  # first-order time constant of the speed; 0 = instant
    rate_limit: float = 0.0  # largest |dw/dt| as a fraction of w_max per second; 0 = none

    def __post_init__(self) -> None:
        for name, value in (("motor tau", self.tau_s), ("motor rate limit", self.rate_limit)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.0 <= value <= 1e4):
                raise MotorError(f"{name} {value!r} is out of range; allowed [0, 10000]")

    @property
    def active(self) -> bool:
        return self.tau_s > 0.0 or self.rate_limit > 0.0

    def vector(self, substep_s: float, w2_max: float) -> np.ndarray:
        v = np.zeros(N_MOTOR)
        if not self.active:
            return v
        v[MP_ON] = 1.0
        v[MP_DECAY] = math.exp(-substep_s / self.tau_s) if self.tau_s > 0.0 else 0.0
        v[MP_MAX_STEP] = self.rate_limit * math.sqrt(w2_max) * substep_s
        return v


@borrowing_kernel
def motor_lag(mp: np.ndarray, target_w2: np.ndarray, omega: np.ndarray, w2_out: np.ndarray) -> None:
    """Advance the four rotor speeds ``omega`` one substep towards ``target_w2``; the applied w^2 into ``w2_out``."""
    for i in range(4):
        wt = math.sqrt(target_w2[i]) if target_w2[i] > 0.0 else 0.0
        w = omega[i]
        d = (wt - w) * (1.0 - mp[MP_DECAY])
        lim = mp[MP_MAX_STEP]
        if lim > 0.0:
            d = -lim if d < -lim else (lim if d > lim else d)
        w = w + d
        omega[i] = w
        w2_out[i] = w * w
