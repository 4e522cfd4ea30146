"""The reference generator: the timed set-points of a mission (Table 3) as position, velocity, acceleration and yaw.

Table 3 gives points and times, not how to move between them (readings #4); the readings are:
- ``ramp`` (default): linear interpolation between the timed points (velocity piecewise constant, acceleration 0);
- ``step``: each point held from its listed time;
- ``step-ahead``: from each listed time the *next* point is the set-point (waypoint navigation).
Before the first time and after the last, the first and the last point are held. Yaw is held from each point's
time (the paper keeps psi_d = 0 throughout).
"""

from __future__ import annotations

import numpy as np

from quadrotor.jit import borrowing_kernel

REFERENCE_MODES = ("ramp", "step", "step-ahead")
# Layout of a reference vector.
R_POS, R_VEL, R_ACC, R_YAW = 0, 3, 6, 9
N_REF = 10


@borrowing_kernel
def reference_at(t: float, times: np.ndarray, points: np.ndarray, yaws: np.ndarray, mode: int,
                 out: np.ndarray) -> None:
    n = times.shape[0]
    for j in range(N_REF):
        out[j] = 0.0
    i = 0  # last index with times[i] <= t (0 before the first time)
    while i + 1 < n and times[i + 1] <= t:
        i += 1
    out[R_YAW] = yaws[i]
    if mode == 0 and i + 1 < n and t >= times[0]:
        span = times[i + 1] - times[i]
        frac = (t - times[i]) / span
        for a in range(3):
            delta = points[i + 1, a] - points[i, a]
            out[R_POS + a] = points[i, a] + frac * delta
            out[R_VEL + a] = delta / span
        return
    k = i
    if mode == 2 and t >= times[0] and i + 1 < n:
        k = i + 1
    for a in range(3):
        out[R_POS + a] = points[k, a]


def mode_code(mode: str) -> int:
    if mode not in REFERENCE_MODES:
        raise ValueError(f"reference reading {mode!r} is not known; allowed: {', '.join(REFERENCE_MODES)}")
    return REFERENCE_MODES.index(mode)
