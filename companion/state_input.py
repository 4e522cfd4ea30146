"""The vehicle state as the companion receives it: one measured state per control period, with its mission time.

Two sources (``--state-source``):
- ``standard`` (default): ``ATTITUDE`` + ``LOCAL_POSITION_NED``, as every autopilot streams them, paired by equal
  ``time_boot_ms`` (the plant puts mission time there). Either half may arrive first; a half whose partner never
  comes is dropped once a newer state has been completed.
- ``hil``: ``HIL_STATE_QUATERNION`` alone (quantised position and velocity, see ``quadrotor.wire``).

The controller time is exactly ``time_boot_ms / 1000`` or ``time_usec / 1e6`` (the in-process loop computes
``k * period_us / 1e6``, the same double), and the answer echoes the state's time in microseconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mavframe.dialect import mavlink
from quadrotor.geodetic import Home
from quadrotor.wire import STATE_SOURCES, HilFields, decode_hil, decode_standard_into

STATE_MESSAGES = (mavlink.MAVLink_attitude_message, mavlink.MAVLink_local_position_ned_message,
                  mavlink.MAVLink_hil_state_quaternion_message)
ATTITUDE, LOCAL_POSITION_NED, HIL_STATE_QUATERNION = (m.id for m in STATE_MESSAGES)
# Pending halves kept at most; older ones are stale resends or losses.
_MAX_PENDING = 8


@dataclass(frozen=True)
class MeasuredState:
    t_us: int  # the state's mission time in microseconds, echoed in the answer
    t: float  # controller time in seconds, computed exactly as the in-process loop does
    xm: np.ndarray  # the paper's 12-state as decoded


class StateAssembler:
    """Turns the messages of one source into :class:`MeasuredState` values."""

    def __init__(self, source: str, home: Home) -> None:
        if source not in STATE_SOURCES:
            raise ValueError(f"state source {source!r} is not known; allowed: {', '.join(STATE_SOURCES)}")
        self.source = source
        self.home = home
        self._att: dict[int, tuple[float, ...]] = {}
        self._pos: dict[int, tuple[float, ...]] = {}
        self._f = np.empty(12)

    def feed(self, msg: Any) -> MeasuredState | None:
        """Take one decoded pymavlink message; return a state when this message completes one."""
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            return self.feed_wire(HIL_STATE_QUATERNION, (msg.time_usec, *msg.attitude_quaternion, msg.rollspeed,
                                                         msg.pitchspeed, msg.yawspeed, msg.lat, msg.lon, msg.alt,
                                                         msg.vx, msg.vy, msg.vz))
        if kind == "ATTITUDE":
            return self.feed_wire(ATTITUDE, (msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw, msg.rollspeed,
                                             msg.pitchspeed, msg.yawspeed))
        if kind == "LOCAL_POSITION_NED":
            return self.feed_wire(LOCAL_POSITION_NED, (msg.time_boot_ms, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
        return None

    def feed_wire(self, msgid: int, v: tuple[Any, ...]) -> MeasuredState | None:
        """Take one state message as its fields in wire order (what :class:`mavframe.FrameDecoder` gives; arrays
        flattened); return a state when this message completes one."""
        if self.source == "hil":
            if msgid != HIL_STATE_QUATERNION:
                return None
            f = HilFields((v[1], v[2], v[3], v[4]), v[5], v[6], v[7], v[8], v[9], v[10], v[11], v[12], v[13])
            return MeasuredState(int(v[0]), v[0] / 1e6, decode_hil(f, self.home))
        if msgid == ATTITUDE:
            return self.feed_values(int(v[0]), v[1:7], None)
        if msgid == LOCAL_POSITION_NED:
            return self.feed_values(int(v[0]), None, v[1:7])
        return None

    def feed_values(self, ms: int, att: tuple[float, ...] | None,
                    pos: tuple[float, ...] | None) -> MeasuredState | None:
        """The standard pair's halves as numbers (ATTITUDE's six, LOCAL_POSITION_NED's six); either may be None."""
        if att is not None:
            self._att[ms] = att
        if pos is not None:
            self._pos[ms] = pos
        if ms not in self._att or ms not in self._pos:
            self._trim()
            return None
        a = self._att.pop(ms)
        p = self._pos.pop(ms)
        self._drop_older_than(ms)
        f = self._f
        f[0:6] = a
        f[6:12] = p
        xm = np.empty(12)
        decode_standard_into(f, xm)
        return MeasuredState(ms * 1000, ms / 1000, xm)

    def _drop_older_than(self, ms: int) -> None:
        for d in (self._att, self._pos):
            for k in [k for k in d if k < ms]:
                del d[k]

    def _trim(self) -> None:
        for d in (self._att, self._pos):
            while len(d) > _MAX_PENDING:
                del d[min(d)]

    def clear(self) -> None:
        self._att.clear()
        self._pos.clear()
