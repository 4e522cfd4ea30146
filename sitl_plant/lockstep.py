"""The per-period exchange with the companion: the state triple out, one ``HIL_ACTUATOR_CONTROLS`` back.

State out, one datagram per period holding three MAVLink 2 frames: ``HIL_STATE_QUATERNION`` (time_usec = mission
time), ``ATTITUDE`` and ``LOCAL_POSITION_NED`` (time_boot_ms = mission time / 1000), with exactly the values of
:func:`quadrotor.wire.encode_hil` / :func:`quadrotor.wire.encode_standard`. Actuators in: controls[0..3] =
w^2 / w^2max; NaN, inf and values outside [0, 1] are clamped (NaN and -inf to 0, +inf to 1) and counted.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mavframe.dialect import mavlink as mav
from quadrotor.geodetic import Home
from quadrotor.wire import HilFields, encode_hil, encode_standard_into
from sitl_plant.framing import FramePacker
from sitl_plant.links import Link


@dataclass
class LockstepCounters:
    states_sent: int = 0
    resends: int = 0
    answers: int = 0
    stale_answers: int = 0  # time_usec of another period (duplicates, late answers)
    unarmed_answers: int = 0  # companion not yet flying (mode without SAFETY_ARMED)
    ignored_answers: int = 0  # no mission running, or a failsafe has the motors
    clamped_values: int = 0


def clamp_controls(c: tuple[float, ...] | list[float]) -> tuple[list[float], int]:
    """controls[0..3] limited to [0, 1]; returns the values and how many needed clamping."""
    out = [0.0, 0.0, 0.0, 0.0]
    bad = 0
    for i in range(4):
        v = c[i]
        if 0.0 <= v <= 1.0:
            out[i] = v
        else:
            bad += 1
            out[i] = 1.0 if v > 1.0 else 0.0  # NaN compares false both ways: it lands on 0
    return out, bad


class StatePacker:
    """Packs the state triple for one link by hand, signed when the link signs (the same bytes as pymavlink's
    signing packer, sharing its timestamp)."""

    def __init__(self, link: Link, sysid: int, compid: int, home: Home) -> None:
        self.link = link
        self.home = home
        self._hsq = FramePacker(mav.MAVLink_hil_state_quaternion_message, sysid, compid)
        self._att = FramePacker(mav.MAVLink_attitude_message, sysid, compid)
        self._lpn = FramePacker(mav.MAVLink_local_position_ned_message, sysid, compid)
        self._std = np.empty(12)

    def datagram(self, t_us: int, x: Any) -> bytes:
        encode_standard_into(x, self._std)
        return self.datagram_from_fields(t_us, self._std.tolist(), encode_hil(x, self.home))

    def datagram_from_fields(self, t_us: int, s: list[float], h: HilFields) -> bytes:
        """The triple from already encoded fields (the 12 standard floats, the HIL fields)."""
        ms = t_us // 1000
        link = self.link
        seq = link.mav.seq
        link.mav.seq = (seq + 3) & 0xFF
        q = h.attitude_quaternion
        if link.signed:
            sg = link.mav.signing
            return (self._hsq.signed_frame(sg, seq, t_us, q[0], q[1], q[2], q[3], h.rollspeed, h.pitchspeed,
                                           h.yawspeed, h.lat, h.lon, h.alt, h.vx, h.vy, h.vz, 0, 0, 0, 0, 0)
                    + self._att.signed_frame(sg, (seq + 1) & 0xFF, ms, *s[0:6])
                    + self._lpn.signed_frame(sg, (seq + 2) & 0xFF, ms, *s[6:12]))
        return (self._hsq.frame(seq, t_us, q[0], q[1], q[2], q[3], h.rollspeed, h.pitchspeed, h.yawspeed, h.lat,
                                h.lon, h.alt, h.vx, h.vy, h.vz, 0, 0, 0, 0, 0)
                + self._att.frame((seq + 1) & 0xFF, ms, *s[0:6])
                + self._lpn.frame((seq + 2) & 0xFF, ms, *s[6:12]))
