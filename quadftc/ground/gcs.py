"""The ground station of a flight: one pymavlink link to the vehicle, what the vehicle's stream says about it, and
the commands a GCS sends (arm, mission start, disarm) with the command protocol's ACK and retransmission.

Every message received goes through :meth:`GroundStation.pump` into :class:`VehicleView`, whatever call is
waiting, so nothing the vehicle reports (a crash ``STATUSTEXT`` during a ``COMMAND_ACK`` wait) is lost.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from mavframe.dialect import common as mavlink
from mavframe.dialect import mavutil
from mavframe.retransmission import Retransmission
from mavframe.statustext import StatusTextReader, text_field
from mavframe.vehicle_events import EventReader, HeardEvent
from quadftc.ground.mission_client import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from quadrotor.protocol import FLIGHT_T0_NAME, FORCE_DISARM_MAGIC, VehicleEvent

FORCE_DISARM = float(FORCE_DISARM_MAGIC)

COMMAND_TIMEOUT_S = 1.0
COMMAND_RETRIES = 4


class GroundStationError(RuntimeError):
    pass


class Interrupted(Exception):  # noqa: N818 - a request, not a bug
    """SIGINT or SIGTERM arrived: every wait ends at its next poll (at most 0.1 s later)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


# Set by the signal handler of cmd_fly / cmd_compare. A handler that raises could fire inside a ctypes callback
# (numba loading a kernel), where the exception is printed and dropped; a flag read by every wait is not lost.
STOP_SIGNAL: list[int] = []


def check_interrupted() -> None:
    if STOP_SIGNAL:
        raise Interrupted(STOP_SIGNAL[0])


def result_text(result: int) -> str:
    e = mavlink.enums["MAV_RESULT"].get(result)
    return f"{e.name}: {e.description.strip()}" if e is not None else f"MAV_RESULT {result}"


def state_text(state: int) -> str:
    e = mavlink.enums["MAV_STATE"].get(state)
    return e.name if e is not None else str(state)


@dataclass
class VehicleView:
    """The vehicle as its telemetry shows it (float32 values, 10-20 Hz of mission time)."""

    system: int | None = None
    component: int | None = None
    autopilot: int | None = None
    heartbeats: int = 0
    armed: bool = False
    custom_mode: int = 0
    system_status: int = 0
    t_ms: int = 0  # mission time of the newest ATTITUDE / LOCAL_POSITION_NED (boot time - FLIGHT_T0)
    position_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tilt_rad: float = 0.0
    w2_normalised: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    mission_seq: int = 0
    mission_total: int = 0
    reached: list[int] = field(default_factory=list)
    statustexts: list[tuple[float, int, str]] = field(default_factory=list)  # (wall, severity, text)
    crash_text: str | None = None
    failsafe_text: str | None = None
    fault_text: str | None = None
    last_rx_wall: float = 0.0
    events: list[HeardEvent] = field(default_factory=list)  # the vehicle's events, in order
    _texts: StatusTextReader = field(default_factory=StatusTextReader)
    flight_t0_ms: int | None = None  # the vehicle's FLIGHT_T0: boot time of the flight's start; None: not heard
    flight_t0_changes: int = 0
    storage_reports: list[str] = field(default_factory=list)  # failed writes, told by either daemon
    _events: dict[int, EventReader] = field(default_factory=dict)  # per component: its texts pair with its events

    def flight_t0_unheard(self) -> None:
        """A flight was started but its FLIGHT_T0 has not come (lost): mission time waits for the next one (the
        vehicle repeats it at 1 Hz) instead of running on the last flight's."""
        self.flight_t0_ms = None
        self.t_ms = 0

    def _flight_t0(self, t0_ms: int) -> None:
        if t0_ms != self.flight_t0_ms:
            self.flight_t0_ms = t0_ms
            self.flight_t0_changes += 1
            self.t_ms = 0

    def _time(self, boot_ms: int) -> None:
        """Time stamps run from the vehicle's boot (never back); mission time is boot time - FLIGHT_T0."""
        t0 = self.flight_t0_ms
        if t0 is not None and boot_ms >= t0:
            self.t_ms = max(self.t_ms, boot_ms - t0)

    @property
    def mission_time_s(self) -> float:
        return self.t_ms / 1000.0

    @property
    def ended_by_vehicle(self) -> bool:
        """The vehicle has said the flight is over: a crash (event or MAV_STATE_EMERGENCY) or its failsafe."""
        return self.crash_text is not None or self.system_status == mavlink.MAV_STATE_EMERGENCY \
            or self.failsafe_text is not None

    def feed(self, m: Any, now: float) -> None:
        t = m.get_type()
        if t == "BAD_DATA":
            return
        if self.system is not None and m.get_srcSystem() != self.system:
            return
        self.last_rx_wall = now
        # The vehicle's state is its autopilot's alone: another component of the system (the companion, routed by
        # the vehicle, or anyone using its ids) says nothing about it. Its STATUSTEXTs and its storage events are
        # still heard.
        if t not in ("STATUSTEXT", "NAMED_VALUE_INT") and self.component is not None \
                and m.get_srcComponent() != self.component:
            return
        if t == "HEARTBEAT":
            if m.type == mavlink.MAV_TYPE_GCS or m.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return
            self.heartbeats += 1
            self.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.custom_mode = int(m.custom_mode)
            self.system_status = int(m.system_status)
        elif t == "ATTITUDE":
            self._time(int(m.time_boot_ms))
            self.tilt_rad = max(abs(m.roll), abs(m.pitch))
        elif t == "LOCAL_POSITION_NED":
            self._time(int(m.time_boot_ms))
            self.position_enu = (float(m.y), float(m.x), -float(m.z))
        elif t == "ACTUATOR_OUTPUT_STATUS":
            self.w2_normalised = tuple(float(v) for v in m.actuator[:4])
        elif t == "NAMED_VALUE_INT":
            if text_field(m.name) == FLIGHT_T0_NAME:
                if self.component is None or m.get_srcComponent() == self.component:  # the vehicle's clock only
                    self._flight_t0(int(m.value))
            else:
                self._event(m)
        elif t == "MISSION_CURRENT":
            self.mission_seq, self.mission_total = int(m.seq), int(m.total)
        elif t == "MISSION_ITEM_REACHED":
            self.reached.append(int(m.seq))
        elif t == "STATUSTEXT":
            self._statustext(m, now)

    def _statustext(self, m: Any, now: float) -> None:
        text = self._texts.feed(m, m.get_srcComponent())
        if text is None:
            return  # a chunk of a longer text
        self.statustexts.append((now, int(m.severity), text))
        self._events.setdefault(m.get_srcComponent(), EventReader()).on_text(text, int(m.severity))

    def _event(self, m: Any) -> None:
        """An event of the vehicle (or of the companion, for its storage): its code, never its words, decides; the
        words are the report."""
        comp = m.get_srcComponent()
        ev = self._events.setdefault(comp, EventReader()).on_named_value_int(m)
        if ev is None:
            return
        words = ev.text or f"{ev.name} at t={ev.t_ms / 1000:.3f} (event {ev.code})"
        if ev.kind is VehicleEvent.STORAGE_FAILED:
            self.storage_reports.append(words)
            return
        if self.component is not None and comp != self.component:
            return
        self.events.append(ev)
        if ev.kind is VehicleEvent.CRASH and self.crash_text is None:
            self.crash_text = words
        elif ev.kind is VehicleEvent.FAILSAFE and self.failsafe_text is None:
            self.failsafe_text = words
        elif ev.kind is VehicleEvent.FAULT_ONSET:
            self.fault_text = words


class GroundStation:
    """A GCS link (pymavlink connection string), system 255 / component 190, heartbeat once a second."""

    def __init__(self, url: str) -> None:
        self.url = url
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=GCS_SYSTEM_ID,
                                                   source_component=GCS_COMPONENT_ID, dialect="common",
                                                   autoreconnect=False)
        except Exception as exc:  # pymavlink raises bare OSError, ValueError ... for a bad URL
            raise GroundStationError(f"cannot open {url}: {exc}") from None
        self.view = VehicleView()
        self._next_hb = 0.0

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> GroundStation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def local_port(self) -> int:
        """The UDP port this link listens on (udpin URLs; port 0 means the system picked one)."""
        return int(self.conn.port.getsockname()[1])

    def _heartbeat_if_due(self, now: float) -> None:
        if now >= self._next_hb:
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                         mavlink.MAV_STATE_ACTIVE)
            self._next_hb = now + 1.0

    def pump(self, timeout_s: float, until: Any = None, interruptible: bool = True) -> Any:
        """Feed every message arriving within ``timeout_s`` into the view; return the first for which
        ``until(msg)`` is true (None when the time is up)."""
        deadline = time.monotonic() + timeout_s
        for _ in range(1_000_000):
            if interruptible:
                check_interrupted()
            now = time.monotonic()
            self._heartbeat_if_due(now)
            if now >= deadline:
                return None
            m = self.conn.recv_match(blocking=True, timeout=min(deadline - now, self._next_hb - now, 0.1))
            if m is None:
                continue
            self.view.feed(m, time.monotonic())
            if until is not None and until(m):
                return m
        return None

    def wait_vehicle(self, timeout_s: float, alive: Any = None) -> None:
        """Wait for an autopilot HEARTBEAT; ``alive()`` returning a reason string aborts the wait early."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.pump(min(0.2, max(0.0, deadline - time.monotonic())),
                          lambda m: m.get_type() == "HEARTBEAT" and m.type != mavlink.MAV_TYPE_GCS
                          and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID)
            if m is not None:
                self.view.system, self.view.component = m.get_srcSystem(), m.get_srcComponent()
                self.view.autopilot = int(m.autopilot)
                self.view.feed(m, time.monotonic())
                return
            why = alive() if alive is not None else None
            if why:
                raise GroundStationError(why)
        raise GroundStationError(f"no vehicle answered on {self.url} within {timeout_s:g} s (no autopilot "
                                 "HEARTBEAT)")

    def command(self, command: int, *params: float, timeout_s: float = COMMAND_TIMEOUT_S,
                retries: int = COMMAND_RETRIES, interruptible: bool = True) -> int:
        """COMMAND_LONG until its COMMAND_ACK (re-sent with confirmation 1, 2, ...); returns MAV_RESULT."""
        v = self.view
        if v.system is None:
            raise GroundStationError("no vehicle: wait_vehicle() first")
        p = [float(x) for x in (*params, 0, 0, 0, 0, 0, 0, 0)][:7]
        retry = Retransmission(timeout_s, retries)
        while retry.send(time.monotonic()):
            self.conn.mav.command_long_send(v.system, v.component, command, retry.sends - 1, *p)  # confirmation
            m = self.pump(timeout_s, lambda m: m.get_type() == "COMMAND_ACK" and m.command == command
                          and m.get_srcSystem() == v.system
                          and getattr(m, "target_system", 0) in (0, GCS_SYSTEM_ID), interruptible)
            if m is None:
                continue
            if m.result == mavlink.MAV_RESULT_IN_PROGRESS:
                m = self.pump(5 * timeout_s, lambda m: m.get_type() == "COMMAND_ACK" and m.command == command
                              and m.result != mavlink.MAV_RESULT_IN_PROGRESS, interruptible)
                if m is None:
                    continue
            return int(m.result)
        name = mavlink.enums["MAV_CMD"][command].name if command in mavlink.enums["MAV_CMD"] else str(command)
        raise GroundStationError(f"no COMMAND_ACK for {name} after {retries + 1} sends ({timeout_s:g} s each)")

    def arm(self) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def start_mission(self) -> int:
        changes = self.view.flight_t0_changes
        r = self.command(mavlink.MAV_CMD_MISSION_START, 0, 0)
        if r == mavlink.MAV_RESULT_ACCEPTED and self.view.flight_t0_changes == changes:
            self.view.flight_t0_unheard()  # the vehicle sends FLIGHT_T0 before the ACK: it was lost
        return r

    def disarm(self, force: bool = True, interruptible: bool = True) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_DISARM if force else 0,
                            interruptible=interruptible)

    def newest_text(self, since_wall: float) -> str | None:
        texts = [t for (w, _s, t) in self.view.statustexts if w >= since_wall]
        return texts[-1] if texts else None

