"""The ground station's side of the MAVLink mission protocol: upload, download, clear.

Follows https://mavlink.io/en/services/mission.html: every message that needs an answer is re-sent when the
answer does not come within the timeout (1500 ms; 250 ms for mission items), at most ``retries`` (5) times, then
the operation fails. Out-of-sequence and duplicated messages are dropped, never treated as errors. A
``MISSION_ACK`` with an error at any point ends the operation with :class:`MissionRejectedError`, which carries the
``MAV_MISSION_RESULT`` by name and meaning.

Items are sent and received as ``MISSION_ITEM_INT``; the vehicle may request them with ``MISSION_REQUEST_INT``
or the deprecated ``MISSION_REQUEST`` (answered with ``MISSION_ITEM_INT``, as the spec says), and a vehicle that
answers a download with the deprecated ``MISSION_ITEM`` is understood too. Only the flight-plan mission type
(``MAV_MISSION_TYPE_MISSION``) is handled. While it waits, the client sends a GCS ``HEARTBEAT`` once a second,
so that a vehicle listening on ``udpin`` learns where to answer.

Every wait has a deadline and every loop a bound: an operation cannot take longer than
``timeouts.operation_bound(count)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

from mavframe.dialect import common as mavlink
from mavframe.dialect import mavutil
from mavframe.mission_protocol import (
    DOWNLOAD_TYPES,
    Download,
    MissionRejectedError,
    MissionTransferError,
    Timeouts,
    item_message,
    result_text,
)
from mavframe.retransmission import Retransmission
from quadrotor.mission import MissionItem

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
MISSION = mavlink.MAV_MISSION_TYPE_MISSION
ACCEPTED = mavlink.MAV_MISSION_ACCEPTED


# The errors and timeouts are the shared protocol core's (mavframe.mission_protocol), under the ground's names.
MissionProtocolError = MissionTransferError
ProtocolTimeouts = Timeouts


class NoVehicleError(MissionProtocolError):
    """No autopilot heartbeat arrived within the timeout."""


def mission_result_text(result: int) -> str:
    """``MAV_MISSION_RESULT`` in words, e.g. ``MAV_MISSION_INVALID_PARAM1: param1 has an invalid value.``"""
    return result_text(mavlink, result)


@dataclass(frozen=True)
class DownloadResult:
    items: list[MissionItem]
    current_seq: int | None  # the item the vehicle flagged as current, if any


@dataclass
class TransferStats:
    """What went over the link in the last operation (for tests and --verbose)."""

    sent: dict[str, int]
    received: dict[str, int]
    timeouts: int = 0

    @classmethod
    def empty(cls) -> TransferStats:
        return cls(sent={}, received={})


class MissionClient:
    """A GCS link to one vehicle. Use as a context manager; :meth:`connect` waits for the vehicle's heartbeat."""

    def __init__(self, url: str, *, heartbeat_timeout_s: float = 5.0, timeouts: ProtocolTimeouts | None = None,
                 target_system: int | None = None, source_system: int = GCS_SYSTEM_ID,
                 source_component: int = GCS_COMPONENT_ID):
        if not heartbeat_timeout_s > 0:
            raise ValueError(f"heartbeat timeout {heartbeat_timeout_s} must be > 0 s")
        self.url = url
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.timeouts = timeouts or ProtocolTimeouts()
        self.want_system = target_system
        self.source_system = source_system
        self.source_component = source_component
        self.target_system: int | None = None
        self.target_component: int | None = None
        self.vehicle_autopilot: int | None = None
        self.stats = TransferStats.empty()
        self._conn: Any = None
        self._owned = True
        self._next_heartbeat = 0.0

    # ------------------------------------------------------------------------------------------- link

    def __enter__(self) -> MissionClient:
        if self._conn is None:  # an attached client is connected already
            self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def connect(self) -> None:
        try:
            self._conn = mavutil.mavlink_connection(self.url, source_system=self.source_system,
                                                    source_component=self.source_component, dialect="common",
                                                    autoreconnect=False)
        except Exception as exc:  # pymavlink raises bare OSErrors, ValueErrors, ... for bad URLs
            raise MissionProtocolError(f"cannot open {self.url}: {exc}") from None
        if not self._conn.mavlink20():
            self.close()
            raise MissionProtocolError(f"{self.url}: pymavlink is not in MAVLink 2 mode (set MAVLINK20=1)")
        deadline = time.monotonic() + self.heartbeat_timeout_s
        while True:
            msg = self._recv_any(("HEARTBEAT",), deadline)
            if msg is None:
                self.close()
                which = "" if self.want_system is None else f" (system {self.want_system})"
                raise NoVehicleError(f"no vehicle{which} answered on {self.url} within "
                                     f"{self.heartbeat_timeout_s:g} s (no autopilot HEARTBEAT)")
            if msg.type == mavlink.MAV_TYPE_GCS or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                continue  # another ground station or a peripheral, not a vehicle
            if self.want_system is not None and msg.get_srcSystem() != self.want_system:
                continue
            self.target_system = msg.get_srcSystem()
            self.target_component = msg.get_srcComponent()
            self.vehicle_autopilot = msg.autopilot
            return

    @classmethod
    def attach(cls, conn: Any, target_system: int, target_component: int,
               timeouts: ProtocolTimeouts | None = None) -> MissionClient:
        """A client on a pymavlink connection someone else owns (e.g. a flight's GCS link), to a vehicle already
        heard. While an operation runs it consumes that connection's messages; :meth:`close` leaves it open."""
        client = cls(getattr(conn, "address", "<attached>"), timeouts=timeouts,
                     source_system=conn.mav.srcSystem, source_component=conn.mav.srcComponent)
        client._conn = conn
        client._owned = False
        client.target_system, client.target_component = target_system, target_component
        return client

    def close(self) -> None:
        if not self._owned:
            self._conn = None
            return
        if self._conn is not None:
            try:
                self._conn.close()
            finally:
                self._conn = None

    def _send(self, name: str, *args: Any) -> None:
        getattr(self._conn.mav, f"{name.lower()}_send")(*args)
        self.stats.sent[name] = self.stats.sent.get(name, 0) + 1

    def _send_message(self, msg: Any) -> None:
        self._conn.mav.send(msg)
        name = msg.get_type()
        self.stats.sent[name] = self.stats.sent.get(name, 0) + 1

    def _heartbeat_if_due(self) -> None:
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                          mavlink.MAV_STATE_ACTIVE)
            self._next_heartbeat = now + 1.0

    def _recv_any(self, types: tuple[str, ...], deadline: float) -> Any:
        """The next message of ``types`` before ``deadline`` (None when it passes); heartbeats go out meanwhile."""
        while True:
            self._heartbeat_if_due()
            now = time.monotonic()
            if now >= deadline:
                return None
            wait = min(deadline, self._next_heartbeat) - now
            msg = self._conn.recv_match(type=list(types), blocking=True, timeout=max(wait, 0.001))
            if msg is not None:
                return msg

    def _recv_mission(self, types: tuple[str, ...], timeout_s: float) -> Any:
        """The next mission-protocol message of ``types`` from our vehicle, for us, of the mission type."""
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self._recv_any(types, deadline)
            if msg is None:
                self.stats.timeouts += 1
                return None
            if msg.get_srcSystem() != self.target_system or msg.get_srcComponent() != self.target_component:
                continue
            if getattr(msg, "target_system", 0) not in (0, self.source_system):
                continue
            if getattr(msg, "mission_type", MISSION) != MISSION:
                continue
            name = msg.get_type()
            self.stats.received[name] = self.stats.received.get(name, 0) + 1
            return msg

    def _require_link(self) -> None:
        if self._conn is None or self.target_system is None:
            raise MissionProtocolError("not connected: call connect() (or use the client as a context manager)")

    # ------------------------------------------------------------------------------------------- operations

    def upload(self, items: list[MissionItem] | tuple[MissionItem, ...]) -> None:
        """MISSION_COUNT -> (MISSION_REQUEST_INT -> MISSION_ITEM_INT)* -> MISSION_ACK."""
        self._require_link()
        items = list(items)
        count = len(items)
        for i, item in enumerate(items):
            if item.seq != i:
                raise ValueError(f"item {i} has seq {item.seq}; items must be numbered 0..{count - 1} in order")
        self.stats = TransferStats.empty()
        t = self.timeouts
        hard_deadline = time.monotonic() + t.operation_bound(count)
        max_messages = 20 * (count + 1) * (t.retries + 1)
        retry = Retransmission(t.default_s, t.retries)
        retry.send(time.monotonic())
        self._send_count(count)
        requested: set[int] = set()
        last_sent: int | None = None
        for _ in range(max_messages):
            if time.monotonic() > hard_deadline:
                break
            msg = self._recv_mission(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"),
                                     retry.left(time.monotonic()))
            if msg is None:
                if not retry.send(time.monotonic()):
                    if not requested:
                        raise MissionProtocolError(f"upload: the vehicle did not request any item after "
                                                   f"MISSION_COUNT was sent {t.retries + 1} times")
                    if count - 1 in requested:
                        raise MissionProtocolError(f"upload: no MISSION_ACK after the last item "
                                                   f"({t.retries + 1} timeouts of {t.default_s:g} s)")
                    raise MissionProtocolError(f"upload: the vehicle stopped requesting items "
                                               f"(it asked for {len(requested)} of {count})")
                if last_sent is None:  # the count (or the first request) was lost: the count is ours to re-send
                    self._send_count(count)
                else:
                    # Re-requesting is the vehicle's job, but if our last item was the final one and its
                    # MISSION_ACK was lost, only the item again brings the ACK again (PX4 re-acks a duplicate
                    # final item); any other vehicle drops an out-of-sequence item and re-requests.
                    self._send_item(items[last_sent])
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type != ACCEPTED:
                    raise MissionRejectedError("upload", msg.type, mavlink)
                if count == 0 or count - 1 in requested:
                    return
                continue  # an ACCEPTED before the last item was asked for is stale (an earlier operation's)
            seq = msg.seq
            if not 0 <= seq < count:
                continue  # the vehicle asked for an item we never announced: nothing sensible to send
            requested.add(seq)
            retry.restart()  # progress: the item sent now is the first send of a fresh budget
            retry.send(time.monotonic())
            self._send_item(items[seq])
            last_sent = seq
        raise MissionProtocolError(f"upload: no MISSION_ACK within the bound of {t.operation_bound(count):.1f} s "
                                   f"or {max_messages} messages")

    def _send_count(self, count: int) -> None:
        self._send("MISSION_COUNT", self.target_system, self.target_component, count, MISSION)

    def _send_item(self, item: MissionItem) -> None:
        self._send_message(item_message(mavlink, item, (self.target_system, self.target_component)))

    def download(self) -> DownloadResult:
        """MISSION_REQUEST_LIST -> MISSION_COUNT -> (MISSION_REQUEST_INT -> MISSION_ITEM_INT)* -> MISSION_ACK.

        Returned items have ``current = 0``; the vehicle's current item is ``current_seq``."""
        self._require_link()
        self.stats = TransferStats.empty()
        d = Download(mavlink, (self.target_system, self.target_component), self.timeouts)
        start = time.monotonic()
        out = d.start(start)
        # the re-sends are bounded by the exchange; what a vehicle sends that is dropped, by time
        while time.monotonic() < start + self.timeouts.operation_bound(d.count or 0):
            for m in out:
                self._send_message(m)
            if d.done:
                return DownloadResult(items=[replace(i, current=0) for i in d.items], current_seq=d.current_seq)
            msg = self._recv_mission(DOWNLOAD_TYPES, max(d.deadline - time.monotonic(), 0.0))
            out = d.on_timeout(time.monotonic()) if msg is None else d.on_message(msg, time.monotonic())
        raise MissionProtocolError(f"download: not complete within the bound of "
                                   f"{self.timeouts.operation_bound(d.count or 0):.1f} s")

    def clear(self) -> None:
        """MISSION_CLEAR_ALL -> MISSION_ACK."""
        self._require_link()
        self.stats = TransferStats.empty()
        t = self.timeouts
        retry = Retransmission(t.default_s, t.retries)
        while retry.send(time.monotonic()):
            self._send("MISSION_CLEAR_ALL", self.target_system, self.target_component, MISSION)
            msg = self._recv_mission(("MISSION_ACK",), retry.left(time.monotonic()))
            if msg is None:
                continue
            if msg.type != ACCEPTED:
                raise MissionRejectedError("clear", msg.type, mavlink)
            return
        raise MissionProtocolError(f"clear: no MISSION_ACK after MISSION_CLEAR_ALL was sent {t.retries + 1} times")
