"""When a flight has crashed (readings #14), as far as the vehicle itself can tell.

The plant judges what is physical: a non-finite state, hitting the ground after take-off, tilting past the limit
(90 degrees by default). The experiment adds its own criteria that need the reference (position error beyond
5 m; loss of yaw control, which is reported but is not a crash): see ``quadftc.lab.verdict``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadrotor.jit import inline_kernel

CRASH_REASONS = ("", "non-finite state", "ground impact", "tilt beyond limit", "position error beyond limit")
CRASH_NONFINITE, CRASH_GROUND, CRASH_TILT, CRASH_POSITION = 1, 2, 3, 4


@dataclass(frozen=True)
class CrashCriteria:
    max_tilt_deg: float = 90.0  # |phi| or |theta| beyond this is a crash
    max_position_error_m: float = 5.0  # judged by the experiment, which knows the reference

    def __post_init__(self) -> None:
        if not 0.0 < self.max_tilt_deg <= 180.0:
            raise ValueError(f"max tilt {self.max_tilt_deg!r} deg is out of range; allowed (0, 180]")
        if not self.max_position_error_m > 0.0:
            raise ValueError(f"max position error {self.max_position_error_m!r} m must be > 0")

    def vector(self) -> np.ndarray:
        return np.array([math.radians(self.max_tilt_deg), self.max_position_error_m])


@inline_kernel
def physical_crash(x: np.ndarray, taken_off: float, crit: np.ndarray) -> int:
    for j in range(x.shape[0]):
        if not math.isfinite(x[j]):
            return CRASH_NONFINITE
    if taken_off != 0.0 and x[10] < 0.0:
        return CRASH_GROUND
    if abs(x[0]) > crit[0] or abs(x[2]) > crit[0]:
        return CRASH_TILT
    return 0
