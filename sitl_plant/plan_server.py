"""The fence and rally plans' transfers, vehicle side: the mission protocol (https://mavlink.io/en/services/mission.html)
with ``mission_type`` ``MAV_MISSION_TYPE_FENCE`` (1) or ``MAV_MISSION_TYPE_RALLY`` (2) on every message, each plan
kept apart from the mission and from the other as PX4 keeps them (a fence upload never touches the mission).

Upload, download and clear as the mission's (sitl_plant/mission_server.py, same retry and protocol timeouts): every
item is checked as it arrives (sitl_plant/geofence.py) and the plan once complete; a failure is acked with its
``MAV_MISSION_RESULT``, a STATUSTEXT names the item and the field, and the previous plan stays. Unlike the mission,
both may be replaced in flight (PX4 takes a new fence in the air). One upload at a time per plan.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mavframe.dialect import mavlink as mav
from mavframe.mission_protocol import item_from_message, item_message
from mavframe.retransmission import Retransmission
from quadrotor.mission import MissionItem
from sitl_plant.geofence import MAX_FENCE_ITEMS, MAX_RALLY_POINTS, FenceChecker, PlanError, check_rally_item
from sitl_plant.mission_server import ACK_REPEAT_S, REQUESTS, RETRY_S

FENCE, RALLY = mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY
PLAN_TYPES = (FENCE, RALLY)
NAMES = {FENCE: "fence", RALLY: "rally"}
Reply = Callable[[Any], None]


class _RallyChecker:
    def add(self, item: MissionItem) -> None:
        check_rally_item(item)

    def finish(self) -> None:
        pass


@dataclass
class _Upload:
    peer: tuple[Any, ...]
    reply: Reply
    target: tuple[int, int]
    count: int
    checker: FenceChecker | _RallyChecker
    retry: Retransmission = field(default_factory=lambda: Retransmission(RETRY_S, REQUESTS - 1))
    items: list[MissionItem] = field(default_factory=list)


class PlanServer:
    """The fence and the rally points the vehicle holds, and their transfers. ``changed(mission_type)`` is called
    after a plan was replaced or cleared."""

    def __init__(self, statustext: Callable[..., None], changed: Callable[[int], None]) -> None:
        self._statustext = statustext
        self._changed = changed
        self.plans: dict[int, tuple[MissionItem, ...]] = {FENCE: (), RALLY: ()}
        self._uploads: dict[int, _Upload] = {}
        self._last_ack: dict[int, tuple[tuple[Any, ...], int, float, int]] = {}  # peer, last seq, time, result

    @property
    def fence(self) -> tuple[MissionItem, ...]:
        return self.plans[FENCE]

    @property
    def rally(self) -> tuple[MissionItem, ...]:
        return self.plans[RALLY]

    @staticmethod
    def _ack(reply: Reply, target: tuple[int, int], result: int, mission_type: int) -> None:
        reply(mav.MAVLink_mission_ack_message(target[0], target[1], result, mission_type))

    def handle(self, m: Any, peer: tuple[Any, ...], reply: Reply) -> None:
        """A mission protocol message of a plan type (already for this vehicle)."""
        t = m.get_type()
        target = (m.get_srcSystem(), m.get_srcComponent())
        kind = int(m.mission_type)
        if t == "MISSION_COUNT":
            self._on_count(m, peer, reply, target, kind)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(m, peer, reply, target, kind)
        elif t == "MISSION_REQUEST_LIST":
            reply(mav.MAVLink_mission_count_message(target[0], target[1], len(self.plans[kind]), kind))
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.plans[kind]
            if not 0 <= m.seq < len(items):
                self._ack(reply, target, mav.MAV_MISSION_INVALID_SEQUENCE, kind)
                return
            reply(item_message(mav, items[m.seq], target, current=0, as_int=(t == "MISSION_REQUEST_INT"),
                               mission_type=kind))
        elif t == "MISSION_CLEAR_ALL":
            self.clear(kind)
            self._ack(reply, target, mav.MAV_MISSION_ACCEPTED, kind)
        # MISSION_ACK from the ground ends a download: no download state here either

    def clear(self, kind: int) -> None:
        self._uploads.pop(kind, None)
        self._commit(kind, [])

    def _commit(self, kind: int, items: list[MissionItem]) -> None:
        self.plans[kind] = tuple(items)
        self._changed(kind)

    def _on_count(self, m: Any, peer: tuple[Any, ...], reply: Reply, target: tuple[int, int], kind: int) -> None:
        up = self._uploads.get(kind)
        if up is not None and up.peer != peer:
            self._ack(reply, target, mav.MAV_MISSION_DENIED, kind)  # busy with another ground station
            return
        if m.count == 0:
            self.clear(kind)
            self._ack(reply, target, mav.MAV_MISSION_ACCEPTED, kind)
            return
        if m.count > (MAX_FENCE_ITEMS if kind == FENCE else MAX_RALLY_POINTS):
            self._uploads.pop(kind, None)
            self._ack(reply, target, mav.MAV_MISSION_NO_SPACE, kind)
            return
        up = _Upload(peer, reply, target, m.count, FenceChecker() if kind == FENCE else _RallyChecker())
        self._uploads[kind] = up
        up.retry.send(time.monotonic())
        self._request(up, kind)

    @staticmethod
    def _request(up: _Upload, kind: int) -> None:
        up.reply(mav.MAVLink_mission_request_int_message(up.target[0], up.target[1], len(up.items), kind))

    def _on_item(self, m: Any, peer: tuple[Any, ...], reply: Reply, target: tuple[int, int], kind: int) -> None:
        up = self._uploads.get(kind)
        if up is None or up.peer != peer:
            last = self._last_ack.get(kind)
            if last is not None and last[0] == peer and m.seq == last[1] and time.monotonic() - last[2] < ACK_REPEAT_S:
                self._ack(reply, target, last[3], kind)  # our final ACK was lost: say it again
            return
        if m.seq != len(up.items):
            self._request(up, kind)  # lost, duplicated or out of order: the expected one again at once
            return
        item = item_from_message(m)
        try:
            up.checker.add(item)
            up.items.append(item)
            if len(up.items) == up.count:
                up.checker.finish()
        except PlanError as e:
            self._fail(kind, up, e.result, str(e))
            return
        up.retry.restart()
        if len(up.items) < up.count:
            up.retry.send(time.monotonic())
            self._request(up, kind)
            return
        del self._uploads[kind]
        self._commit(kind, up.items)
        self._last_ack[kind] = (up.peer, up.count - 1, time.monotonic(), mav.MAV_MISSION_ACCEPTED)
        self._ack(up.reply, up.target, mav.MAV_MISSION_ACCEPTED, kind)
        self._statustext(mav.MAV_SEVERITY_INFO, f"{NAMES[kind]}: {up.count} items accepted")

    def _fail(self, kind: int, up: _Upload, result: int, why: str) -> None:
        del self._uploads[kind]
        self._last_ack[kind] = (up.peer, len(up.items), time.monotonic(), result)
        self._statustext(mav.MAV_SEVERITY_WARNING, f"{NAMES[kind]} rejected: {why}")
        self._ack(up.reply, up.target, result, kind)

    def poll(self, now: float) -> None:
        """Upload timers: re-request the expected item, or give up (the plan held stays)."""
        for kind, up in list(self._uploads.items()):
            if not up.retry.overdue(now):
                continue
            if up.retry.send(now):
                self._request(up, kind)
                continue
            del self._uploads[kind]
            self._statustext(mav.MAV_SEVERITY_WARNING,
                             f"{NAMES[kind]} upload timed out waiting for item {len(up.items)}")
            self._ack(up.reply, up.target, mav.MAV_MISSION_OPERATION_CANCELLED, kind)

    def next_deadline(self) -> float | None:
        return min((up.retry.deadline for up in self._uploads.values()), default=None)
