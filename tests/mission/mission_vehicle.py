"""The mission tests' vehicle: one that follows https://mavlink.io/en/services/mission.html literally, on loopback
UDP in a thread of the test, with the faults a test asks of it (lost, duplicated, out-of-order messages,
rejections, a mute vehicle, no heartbeat); the ground side's client with short timeouts; ``quadftc mission`` as a
process."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from quadftc.ground import mission_files as mf
from quadftc.ground.mission_client import (
    MissionClient,
    ProtocolTimeouts,
)
from quadrotor.mission import MissionItem
from support.processes import REPO, child_env

SQUARE = mf.load_mission(REPO / "missions" / "square.plan").items
# Short timeouts keep the loss tests fast; the vehicle re-requests on its own (shorter) item timeout.
FAST = ProtocolTimeouts(default_s=0.3, item_s=0.1, retries=5)
VEHICLE_ITEM_TIMEOUT_S = 0.1


def msg_seq(msg) -> int | None:
    return getattr(msg, "seq", None)


@dataclass
class Faults:
    """What the network (or the vehicle) does wrong. Keys are (message type, seq or None for any seq)."""

    drop_out: dict[tuple[str, int | None], int] = field(default_factory=dict)  # vehicle -> GCS, how many
    drop_in: dict[tuple[str, int | None], int] = field(default_factory=dict)  # GCS -> vehicle, how many
    duplicate_late: frozenset[str] = frozenset()  # send these twice, the copy after the next message (reorder)
    mute: bool = False  # heartbeats, but never a mission answer
    heartbeat: bool = True
    request_type: str = "MISSION_REQUEST_INT"  # or the deprecated MISSION_REQUEST
    reject_item: dict[int, int] = field(default_factory=dict)  # seq -> MAV_MISSION_RESULT
    reack_duplicate_last_item: bool = True  # PX4 re-sends the ACK when the final item comes again
    noise: bool = False  # before each answer, mission messages that are not for this GCS


class SpecVehicle(threading.Thread):
    """A mission server per the devguide: requests items in order with a 250 ms (here shorter) timeout and
    5 re-requests, drops out-of-sequence items and re-requests the expected one, rejects with MISSION_ACK."""

    def __init__(self, url: str, faults: Faults | None = None, mission: list[MissionItem] | None = None,
                 current_seq: int = 0, sysid: int = 1, compid: int = 1):
        super().__init__(daemon=True)
        self.url = url
        self.faults = faults or Faults()
        self.mission = list(mission or [])
        self.current_seq = current_seq
        self.sysid, self.compid = sysid, compid
        self.sent: list[tuple[str, int | None]] = []
        self.received: list[tuple[str, int | None]] = []
        self.acks_received: list[int] = []
        self.stop_event = threading.Event()
        self.changed = threading.Condition()
        self.ready = threading.Event()
        self.error: BaseException | None = None
        self._late: list = []
        self._rx: dict | None = None  # upload in progress: count, expected, items, deadline, retries
        self._last_upload_count: int | None = None

    # --------------------------------------------------------------------------------------------- plumbing

    def run(self) -> None:
        try:
            self.conn = mavutil.mavlink_connection(self.url, source_system=self.sysid,
                                                   source_component=self.compid, dialect="common")
            self.ready.set()
            next_hb = 0.0
            while not self.stop_event.is_set():
                now = time.monotonic()
                if self.faults.heartbeat and now >= next_hb:
                    self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                                 mavlink.MAV_STATE_STANDBY)
                    next_hb = now + 0.2
                if self._rx is not None and now >= self._rx["deadline"]:
                    self._rx_timeout()
                msg = self.conn.recv_match(blocking=True, timeout=0.01)
                if msg is None or msg.get_type() == "BAD_DATA":
                    continue
                key = (msg.get_type(), msg_seq(msg))
                if self._take(self.faults.drop_in, key):
                    continue
                with self.changed:
                    self.received.append(key)
                    self.changed.notify_all()
                if self.faults.mute or getattr(msg, "target_system", self.sysid) not in (0, self.sysid):
                    continue
                if getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_MISSION:
                    continue
                self._handle(msg)
        except BaseException as exc:  # surfaced by the fixture
            self.error = exc
            self.ready.set()
        finally:
            if hasattr(self, "conn"):
                self.conn.close()

    def wait_until(self, predicate, timeout_s: float = 3.0) -> bool:
        """Wait (bounded) until ``predicate()`` holds for what this vehicle has received."""
        with self.changed:
            return self.changed.wait_for(predicate, timeout_s)

    @staticmethod
    def _take(rules: dict, key: tuple[str, int | None]) -> bool:
        for k in (key, (key[0], None)):
            if rules.get(k, 0) > 0:
                rules[k] -= 1
                return True
        return False

    def _out(self, msg) -> None:
        key = (msg.get_type(), msg_seq(msg))
        if self.faults.noise:
            # an error ACK for another GCS, and a geofence request for us: neither may disturb the transfer
            self.conn.mav.send(self.conn.mav.mission_ack_encode(42, 190, mavlink.MAV_MISSION_ERROR, 0))
            self.conn.mav.send(self.conn.mav.mission_request_int_encode(255, 190, 0, mavlink.MAV_MISSION_TYPE_FENCE))
        if self._take(self.faults.drop_out, key):
            return
        self.sent.append(key)  # logged before it leaves: whoever reacts to it sees it logged
        self.conn.mav.send(msg)
        late, self._late = self._late, []
        for copy in late:  # arrives after `msg`, though it was sent before: out of order
            self.sent.append((copy.get_type(), msg_seq(copy)))
            self.conn.mav.send(copy)
        if key[0] in self.faults.duplicate_late:
            self._late.append(msg)

    def _ack(self, result: int) -> None:
        self._out(self.conn.mav.mission_ack_encode(255, 190, result, 0))

    def _request(self, seq: int) -> None:
        if self.faults.request_type == "MISSION_REQUEST":
            self._out(self.conn.mav.mission_request_encode(255, 190, seq, 0))
        else:
            self._out(self.conn.mav.mission_request_int_encode(255, 190, seq, 0))

    # --------------------------------------------------------------------------------------------- protocol

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            if msg.count == 0:
                self._rx = None
                self.mission = []
                self._ack(mavlink.MAV_MISSION_ACCEPTED)
                return
            self._rx = {"count": msg.count, "expected": 0, "items": [], "retries": 5}
            self._rx_request()
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._rx_item(msg)
        elif kind in ("MISSION_REQUEST_LIST",):
            self._out(self.conn.mav.mission_count_encode(255, 190, len(self.mission), 0))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(self.mission):
                self._ack(mavlink.MAV_MISSION_INVALID_SEQUENCE)
                return
            i = self.mission[msg.seq]
            self._out(self.conn.mav.mission_item_int_encode(
                255, 190, i.seq, i.frame, i.command, int(i.seq == self.current_seq), i.autocontinue, i.param1,
                i.param2, i.param3, i.param4, i.x, i.y, i.z, 0))
        elif kind == "MISSION_ACK":
            with self.changed:
                self.acks_received.append(msg.type)
                self.changed.notify_all()
        elif kind == "MISSION_CLEAR_ALL":
            self._rx = None
            self.mission = []
            self._ack(mavlink.MAV_MISSION_ACCEPTED)

    def _rx_request(self) -> None:
        self._rx["deadline"] = time.monotonic() + VEHICLE_ITEM_TIMEOUT_S
        self._request(self._rx["expected"])

    def _rx_timeout(self) -> None:
        if self._rx["retries"] == 0:
            self._rx = None  # give up: back to idle, the old mission stays
            return
        self._rx["retries"] -= 1
        self._rx_request()

    def _rx_item(self, msg) -> None:
        rx = self._rx
        if rx is None:
            if (self.faults.reack_duplicate_last_item and self._last_upload_count is not None
                    and msg.seq == self._last_upload_count - 1):
                self._ack(mavlink.MAV_MISSION_ACCEPTED)
            return
        if msg.seq != rx["expected"]:
            self._rx_request()  # out of sequence: drop it, ask for the expected one
            return
        if msg.seq in self.faults.reject_item:
            self._rx = None
            self._ack(self.faults.reject_item[msg.seq])
            return
        rx["items"].append(MissionItem(seq=msg.seq, command=msg.command, frame=msg.frame, param1=msg.param1,
                                       param2=msg.param2, param3=msg.param3, param4=msg.param4, x=msg.x, y=msg.y,
                                       z=msg.z, autocontinue=msg.autocontinue, current=msg.current))
        rx["expected"] += 1
        rx["retries"] = 5
        if rx["expected"] == rx["count"]:
            self.mission = rx["items"]
            self._last_upload_count = rx["count"]
            self._rx = None
            self._ack(mavlink.MAV_MISSION_ACCEPTED)
        else:
            self._rx_request()


def client(url: str, timeouts: ProtocolTimeouts = FAST, **kw) -> MissionClient:
    return MissionClient(url, heartbeat_timeout_s=3.0, timeouts=timeouts, **kw)


def requests_sent(v: SpecVehicle) -> list[int | None]:
    return [seq for kind, seq in v.sent if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]


def quadftc(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "quadftc", "mission", *args], capture_output=True, text=True,
                          timeout=timeout, env=child_env(), cwd=REPO)
