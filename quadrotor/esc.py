"""ESC telemetry as the plant reports it: the applied squared motor speed as the integer ``rpm`` field of
``ESC_TELEMETRY_1_TO_4``, and back.

The plant's telemetry sends ``rpm = round(sqrt(w^2) * 60 / (2 pi))`` with w^2 in the paper's units (so "rpm" is
the speed in the paper's units of w, times 60 / 2 pi; 270 at [w^2]max = 800). One rpm step is 2 pi / 60 = 0.105
units of w, i.e. 2 w 0.105 ~ 6 units of w^2 at full speed (quantisation error +-3, 0.4 % of [w^2]max). The
companion's fault detection and the in-process simulation both use these functions, so a flight through the
stack and ``quadftc simulate`` see the same numbers.
"""

from __future__ import annotations

import math

import numpy as np

from quadrotor.jit import borrowing_kernel

RPM_MAX = 65535  # uint16 field
RPM_PER_W = 60.0 / (2.0 * math.pi)


@borrowing_kernel
def esc_rpm(w2: float) -> float:
    """The ``rpm`` field for an applied squared speed ``w2`` (half-to-even rounding, as Python's round)."""
    v = np.rint(math.sqrt(max(0.0, w2)) * RPM_PER_W)
    return v if v < RPM_MAX else float(RPM_MAX)


@borrowing_kernel
def w2_from_rpm(rpm: float) -> float:
    """The squared speed (paper units) that an ``rpm`` field stands for."""
    w = rpm / RPM_PER_W
    return w * w


@borrowing_kernel
def esc_sample_into(w2_applied: np.ndarray, fresh: float, out: np.ndarray) -> None:
    """The companion's ESC input vector: [rpm1..rpm4, fresh]; ``fresh`` = 1 when a new message arrived."""
    for i in range(4):
        out[i] = esc_rpm(w2_applied[i])
    out[4] = fresh
