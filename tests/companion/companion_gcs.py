"""A minimal ground station for the companion's process tests: pymavlink on the plant's ground-station link, the
vehicle's events, mission time and heartbeats noted as they come, mission upload and commands, every wait bounded."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import time
from typing import TYPE_CHECKING, Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from quadrotor.mission import MissionItem
from quadrotor.protocol import EVENT_VALUE_NAME

if TYPE_CHECKING:
    from companion_stack import Proc


class Gcs:
    """A minimal ground station on ``udpin:127.0.0.1:PORT`` (the plant's GCS link sends here)."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                               dialect="common")
        self.statustexts: list[str] = []
        self.events: list[tuple[int, int]] = []  # the vehicle's events: (code, time_boot_ms), quadrotor.protocol
        self.reached: list[int] = []
        self.last_time_ms = 0  # mission time: the vehicle's boot-time stamps minus its FLIGHT_T0
        self.flight_t0_ms: int | None = None
        self.heartbeat: Any = None

    def close(self) -> None:
        self.conn.close()

    def saw(self, *kinds: int) -> bool:
        """Whether the vehicle announced any of these events (by code, whatever its words)."""
        return any(code in kinds for code, _ in self.events)

    def _note(self, m: Any) -> None:
        t = m.get_type()
        if t == "STATUSTEXT":
            self.statustexts.append(m.text)
        elif t == "NAMED_VALUE_INT" and m.name == EVENT_VALUE_NAME and m.get_srcSystem() == 1 \
                and m.get_srcComponent() == 1:
            self.events.append((int(m.value), int(m.time_boot_ms)))
        elif t == "MISSION_ITEM_REACHED":
            self.reached.append(m.seq)
        elif t == "HEARTBEAT" and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
            self.heartbeat = m
        elif t == "NAMED_VALUE_INT" and m.name == "FLIGHT_T0" and m.get_srcComponent() == 1 \
                and m.value != self.flight_t0_ms:
            self.flight_t0_ms, self.last_time_ms = m.value, 0
        elif t in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT") and m.get_srcSystem() == 1 \
                and m.get_srcComponent() == 1 and self.flight_t0_ms is not None:  # the vehicle's clock only
            self.last_time_ms = max(self.last_time_ms, m.time_boot_ms - self.flight_t0_ms)

    def recv(self, types: list[str] | None, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(blocking=True, timeout=min(left, 0.1))
            if m is None:
                continue
            self._note(m)
            if types is None or m.get_type() in types:
                return m

    def wait_for(self, pred: Any, timeout: float, what: str) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv(None, min(0.2, max(0.0, deadline - time.monotonic())))
            if m is not None and pred(m):
                return m
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def wait_vehicle(self, timeout: float = 10.0) -> None:
        self.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, timeout,
                      "the plant's heartbeat")

    def upload(self, items: list[MissionItem], timeout: float = 10.0) -> None:
        mav = self.conn.mav
        mav.mission_count_send(1, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
        deadline = time.monotonic() + timeout
        last_send = time.monotonic()
        while time.monotonic() < deadline:
            m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 0.5)
            if m is None:
                if time.monotonic() - last_send > 1.5:
                    mav.mission_count_send(1, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
                    last_send = time.monotonic()
                continue
            if m.get_type() == "MISSION_ACK":
                assert m.type == mavlink.MAV_MISSION_ACCEPTED, f"upload rejected: {m}"
                return
            it = items[m.seq]
            mav.mission_item_int_send(1, 1, it.seq, it.frame, it.command, 1 if it.seq == 0 else 0, it.autocontinue,
                                      it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                                      mavlink.MAV_MISSION_TYPE_MISSION)
            last_send = time.monotonic()
        raise AssertionError("mission upload timed out")

    def command(self, cmd: int, *params: float, timeout: float = 5.0) -> int:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        for _ in range(5):
            self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
            m = self.recv(["COMMAND_ACK"], timeout / 5)
            while m is not None and m.command != cmd:
                m = self.recv(["COMMAND_ACK"], timeout / 5)
            if m is not None:
                return int(m.result)
        raise AssertionError(f"no COMMAND_ACK for command {cmd}")

    def arm_and_start(self) -> None:
        assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        assert self.command(mavlink.MAV_CMD_MISSION_START, 0, 0) == mavlink.MAV_RESULT_ACCEPTED

    def force_disarm(self) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)

    def wait_mission_time(self, t_s: float, timeout: float, procs: list[Proc] | None = None) -> None:
        deadline = time.monotonic() + timeout
        while self.last_time_ms < t_s * 1000:
            if time.monotonic() > deadline:
                logs = "\n".join(p.log()[-3000:] for p in procs or [])
                raise AssertionError(f"mission time {self.last_time_ms / 1000} s < {t_s} s after {timeout} s\n{logs}")
            self.recv(None, 0.2)
