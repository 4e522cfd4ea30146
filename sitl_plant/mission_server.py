"""The mission protocol, vehicle side (https://mavlink.io/en/services/mission.html), PX4 convention: seq 0 is the
first mission item, not home.

Upload: ``MISSION_COUNT`` -> the plant requests each item with ``MISSION_REQUEST_INT``, re-requesting after
``RETRY_S`` and giving up after ``TIMEOUT_S`` without progress (``MISSION_ACK`` ``OPERATION_CANCELLED``); items
with an unexpected seq (lost, duplicated, out of order) are ignored and the expected one re-requested. Each item is
checked as it arrives and the whole mission once complete; a failure is acked with the matching
``MAV_MISSION_RESULT`` and the previous mission stays. ``MISSION_ITEM`` (float) is accepted as well as
``MISSION_ITEM_INT``. Download: ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT``; ``MISSION_REQUEST_INT`` ->
``MISSION_ITEM_INT`` and the deprecated ``MISSION_REQUEST`` -> ``MISSION_ITEM``; the vehicle side of a download
is stateless, so any re-request is answered. Messages of the fence and rally types go to the plan server
(sitl_plant/plan_server.py), which keeps those plans apart; ``MISSION_CLEAR_ALL`` of ``MAV_MISSION_TYPE_ALL`` clears
all three. While a mission runs the plan cannot be replaced or cleared (``MAV_MISSION_DENIED``).

Progress is the plant's: item i counts as reached when mission time passes t_i of the schedule
(:func:`quadrotor.mission.schedule_from_items`), and is then the current item.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mavframe.dialect import mavlink as mav
from mavframe.mission_protocol import item_from_message, item_message
from mavframe.retransmission import Retransmission
from quadrotor.geodetic import Home
from quadrotor.mission import (
    POSITION_COMMANDS,
    SUPPORTED_FRAMES,
    MissionError,
    MissionItem,
    Schedule,
    schedule_from_items,
)
from quadrotor.mission_items import DO_JUMP, FLOWN, POSITIONAL, SKIPPED, is_timed, validate_vehicle_item
from quadrotor.protocol import VehicleEvent

log = logging.getLogger(__name__)

RETRY_S = 0.25  # PX4's MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT
TIMEOUT_S = 5.0  # PX4's MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT
MAX_ITEMS = 1000
REQUESTS = round(TIMEOUT_S / RETRY_S)  # requests of one item before the upload is given up
ACK_REPEAT_S = 5.0  # how long a re-sent last item still gets the final ACK again

Reply = Callable[[Any], None]


def item_result(item: MissionItem) -> int:
    """The MAV_MISSION_RESULT for an item that :func:`validate_vehicle_item` refuses (same checks, same order)."""
    c = item.command
    if c in POSITION_COMMANDS:
        if item.frame not in SUPPORTED_FRAMES:
            return mav.MAV_MISSION_UNSUPPORTED_FRAME
        if not math.isfinite(item.param1) or item.param1 < 0.0:
            return mav.MAV_MISSION_INVALID_PARAM1
        if not math.isfinite(item.param2):
            return mav.MAV_MISSION_INVALID_PARAM2
        if not math.isfinite(item.z):
            return mav.MAV_MISSION_INVALID_PARAM7
        if not -900_000_000 <= item.x <= 900_000_000:
            return mav.MAV_MISSION_INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return mav.MAV_MISSION_INVALID_PARAM6_Y
        if math.isinf(item.param4):
            return mav.MAV_MISSION_INVALID_PARAM4
        return mav.MAV_MISSION_ERROR
    if c not in FLOWN and c not in SKIPPED:
        return mav.MAV_MISSION_UNSUPPORTED
    if c in POSITIONAL:
        if item.frame not in SUPPORTED_FRAMES:
            return mav.MAV_MISSION_UNSUPPORTED_FRAME
        if not math.isfinite(item.z):
            return mav.MAV_MISSION_INVALID_PARAM7
        if not -900_000_000 <= item.x <= 900_000_000:
            return mav.MAV_MISSION_INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return mav.MAV_MISSION_INVALID_PARAM6_Y
    return mav.MAV_MISSION_INVALID_PARAM1  # the time of a loiter or delay, the target of a jump


def mission_error(items: list[MissionItem]) -> str | None:
    """What makes the whole mission unflyable (a DO_JUMP to an item it does not have), or None."""
    for it in items:
        if it.command == DO_JUMP and not 0 <= int(it.param1) < len(items):
            return f"mission item {it.seq}: DO_JUMP to item {int(it.param1)}, which the mission does not have"
    return None


@dataclass
class _Upload:
    peer: tuple[Any, ...]
    reply: Reply
    target: tuple[int, int]
    count: int
    # the next item re-requested every RETRY_S, the upload given up TIMEOUT_S after the last progress
    retry: Retransmission = field(default_factory=lambda: Retransmission(RETRY_S, REQUESTS - 1))
    items: list[MissionItem] = field(default_factory=list)


class MissionServer:
    def __init__(self, sysid: int, compid: int, home: Home, is_running: Callable[[], bool],
                 statustext: Callable[..., None], refuse: Callable[[str], None],
                 broadcast: Callable[[Any], None]) -> None:
        self.sysid, self.compid = sysid, compid
        self.home = home
        self._is_running = is_running
        self._statustext = statustext  # to every link: what the vehicle's mission became
        self._refuse = refuse  # to the requester only, rate-limited
        self._broadcast = broadcast
        self.items: tuple[MissionItem, ...] = ()
        self.schedule: Schedule | None = None
        self._times_us: list[int] = []
        self.current = 0
        self.reached = -1  # highest item reached in the running mission
        self.started = False
        self.offset_us = 0  # the timed schedule runs from mission time offset_us (a leg resumed at an item)
        self.paused = True  # not in the timed schedule (another mode, or flying to the item it resumes at)
        self._upload: _Upload | None = None
        self._last_ack: tuple[tuple[Any, ...], int, float, int] | None = None  # peer, last seq, time, result
        self.counters = {"re_requests": 0, "ignored_items": 0, "uploads": 0, "failed_uploads": 0}
        self.plans: Any = None  # the fence and rally plans' server (sitl_plant/plan_server.py), set by the autopilot

    # -- state -------------------------------------------------------------------------------------------------
    @property
    def timed(self) -> bool:
        """The mission held is the paper's timed kind (quadrotor.mission_items.is_timed), flown by the companion."""
        return self.schedule is not None

    @property
    def complete(self) -> bool:
        return self.started and bool(self.items) and self.reached >= len(self.items) - 1

    def mission_state(self) -> int:
        if not self.items:
            return mav.MISSION_STATE_NO_MISSION
        if not self.started:
            return mav.MISSION_STATE_NOT_STARTED
        return mav.MISSION_STATE_COMPLETE if self.complete else mav.MISSION_STATE_ACTIVE

    def mission_current(self) -> Any:
        return mav.MAVLink_mission_current_message(self.current, len(self.items), self.mission_state(),
                                                   1 if self.started else 0)

    def start(self) -> None:
        """MISSION_START: mission time 0, nothing reached yet."""
        self.started = True
        self.paused = False
        self.offset_us = 0
        self.reached = -1
        self.current = 0

    def resume(self, item: int, t_us: int) -> None:
        """The timed schedule from ``item`` on, that item's time being mission time ``t_us`` (a new leg)."""
        self.started = True
        self.paused = False
        self.offset_us = t_us - self._times_us[item]
        self.reached = item - 1
        self.current = item

    def pause(self) -> None:
        self.paused = True

    def point(self, item: int) -> tuple[float, float, float]:
        """The ENU point of an item (metres about home)."""
        assert self.schedule is not None
        e, n, u = self.schedule.points[item]
        return float(e), float(n), float(u)

    def yaw(self, item: int) -> float:
        assert self.schedule is not None
        return float(self.schedule.yaw[item])

    def stop(self) -> None:
        self.started = False
        self.paused = True

    def progress(self, t_us: int) -> list[Any]:
        """Messages announcing items reached by mission time ``t_us`` (MISSION_ITEM_REACHED, MISSION_CURRENT)."""
        out: list[Any] = []
        if not self.started or self.paused:
            return out
        times = self._times_us
        t_us -= self.offset_us
        while self.reached + 1 < len(times) and t_us >= times[self.reached + 1]:
            self.reached += 1
            out.append(mav.MAVLink_mission_item_reached_message(self.reached))
        if out:
            self.current = self.reached
            out.append(self.mission_current())
        return out

    def set_current(self, seq: int) -> bool:
        """Not while the timed schedule runs (the vehicle resumes at an item as a new leg: Autopilot.set_mode)."""
        if self.started and not self.paused and self._is_running():
            return False
        if not 0 <= seq < len(self.items):
            return False
        self.current = seq
        self._broadcast(self.mission_current())
        return True

    def _commit(self, items: list[MissionItem], schedule: Schedule | None) -> None:
        self.items = tuple(items)
        self.schedule = schedule
        self._times_us = [] if schedule is None else [int(round(t * 1e6)) for t in schedule.times]
        self.current = 0
        self.reached = -1
        self.started = False
        self._broadcast(self.mission_current())

    # -- protocol ----------------------------------------------------------------------------------------------
    def _for_us(self, m: Any) -> bool:
        # MISSION_CURRENT, MISSION_ITEM_REACHED are a vehicle's reports, addressed to nobody: not for us
        return getattr(m, "target_system", None) in (0, self.sysid) and \
            getattr(m, "target_component", None) in (0, self.compid)

    def _ack(self, reply: Reply, target: tuple[int, int], result: int, mission_type: int) -> None:
        reply(mav.MAVLink_mission_ack_message(target[0], target[1], result, mission_type))

    def handle(self, m: Any, peer: tuple[Any, ...], reply: Reply) -> None:
        if not self._for_us(m):
            return
        t = m.get_type()
        target = (m.get_srcSystem(), m.get_srcComponent())
        mission_type = getattr(m, "mission_type", mav.MAV_MISSION_TYPE_MISSION)
        if mission_type in (mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY) and self.plans is not None:
            self.plans.handle(m, peer, reply)
            return
        if t == "MISSION_COUNT":
            self._on_count(m, peer, reply, target, mission_type)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(m, peer, reply, target, mission_type)
        elif t == "MISSION_REQUEST_LIST":
            if mission_type != mav.MAV_MISSION_TYPE_MISSION:
                self._ack(reply, target, mav.MAV_MISSION_UNSUPPORTED, mission_type)
            else:
                reply(mav.MAVLink_mission_count_message(target[0], target[1], len(self.items), mission_type))
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._on_request(m, reply, target, mission_type, as_int=(t == "MISSION_REQUEST_INT"))
        elif t == "MISSION_CLEAR_ALL":
            self._on_clear(reply, target, mission_type)
        elif t == "MISSION_SET_CURRENT" and not self.set_current(m.seq):
            self._refuse(f"mission: cannot set current item {m.seq}")
            reply(self.mission_current())
        # MISSION_ACK from the ground ends a download; the vehicle side keeps no download state.

    def _on_count(self, m: Any, peer: tuple[Any, ...], reply: Reply, target: tuple[int, int],
                  mission_type: int) -> None:
        if mission_type != mav.MAV_MISSION_TYPE_MISSION:
            self._ack(reply, target, mav.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self._is_running():
            self._refuse("mission: upload refused while the mission runs")
            self._ack(reply, target, mav.MAV_MISSION_DENIED, mission_type)
            return
        up = self._upload
        if up is not None and up.peer != peer:
            self._ack(reply, target, mav.MAV_MISSION_DENIED, mission_type)  # busy with another ground station
            return
        if m.count == 0:
            self._upload = None
            self._commit([], None)
            self._ack(reply, target, mav.MAV_MISSION_ACCEPTED, mission_type)
            return
        if m.count > MAX_ITEMS:
            self._upload = None
            self._ack(reply, target, mav.MAV_MISSION_NO_SPACE, mission_type)
            return
        self._upload = _Upload(peer, reply, target, m.count)
        self._request_next(time.monotonic())

    def _request_next(self, now: float) -> None:
        """Request the next item: a send of its budget (a re-request of an item out of sequence is an answer, not
        a retransmission: it leaves the budget and the timer alone)."""
        up = self._upload
        assert up is not None
        if up.retry.sends == 0:
            up.retry.send(now)
        self._send_request(up)

    def _send_request(self, up: _Upload) -> None:
        up.reply(mav.MAVLink_mission_request_int_message(up.target[0], up.target[1], len(up.items),
                                                         mav.MAV_MISSION_TYPE_MISSION))

    def _on_item(self, m: Any, peer: tuple[Any, ...], reply: Reply, target: tuple[int, int],
                 mission_type: int) -> None:
        up = self._upload
        if up is None or up.peer != peer:
            last = self._last_ack
            if last is not None and last[0] == peer and m.seq == last[1] and time.monotonic() - last[2] < ACK_REPEAT_S:
                self._ack(reply, target, last[3], mission_type)  # our final ACK was lost: say it again
            return
        if mission_type != mav.MAV_MISSION_TYPE_MISSION or m.seq != len(up.items):
            self.counters["ignored_items"] += 1
            self.counters["re_requests"] += 1
            self._send_request(up)
            return
        item = item_from_message(m)
        try:
            validate_vehicle_item(item)
        except MissionError as e:
            self._fail(up, item_result(item), str(e))
            return
        up.items.append(item)
        up.retry.restart()
        if len(up.items) < up.count:
            self._request_next(time.monotonic())
            return
        try:
            # a PX4 mission (not the timed kind) has no schedule: the plant flies it item by item
            schedule = schedule_from_items(up.items, self.home) if is_timed(up.items) else None
            why = mission_error(up.items)
            if why is not None:
                raise MissionError(why)
        except MissionError as e:
            self._fail(up, mav.MAV_MISSION_INVALID, str(e))
            return
        self._upload = None
        self._commit(up.items, schedule)
        self.counters["uploads"] += 1
        self._last_ack = (up.peer, up.count - 1, time.monotonic(), mav.MAV_MISSION_ACCEPTED)
        self._ack(up.reply, up.target, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)
        self._statustext(mav.MAV_SEVERITY_INFO, f"mission: {up.count} items accepted",
                         event=VehicleEvent.MISSION_ACCEPTED)

    def _fail(self, up: _Upload, result: int, why: str) -> None:
        self._upload = None
        self.counters["failed_uploads"] += 1
        self._last_ack = (up.peer, len(up.items), time.monotonic(), result)
        self._statustext(mav.MAV_SEVERITY_WARNING, f"mission rejected: {why}", event=VehicleEvent.MISSION_REJECTED)
        self._ack(up.reply, up.target, result, mav.MAV_MISSION_TYPE_MISSION)

    def _on_request(self, m: Any, reply: Reply, target: tuple[int, int], mission_type: int, as_int: bool) -> None:
        if mission_type != mav.MAV_MISSION_TYPE_MISSION:
            self._ack(reply, target, mav.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if not 0 <= m.seq < len(self.items):
            self._ack(reply, target, mav.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        it = self.items[m.seq]
        cur = 1 if m.seq == self.current else 0
        reply(item_message(mav, it, target, current=cur, as_int=as_int, mission_type=mission_type))

    def _on_clear(self, reply: Reply, target: tuple[int, int], mission_type: int) -> None:
        if mission_type not in (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_ALL):
            self._ack(reply, target, mav.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self._is_running():
            self._ack(reply, target, mav.MAV_MISSION_DENIED, mission_type)
            return
        self._upload = None
        self._commit([], None)
        if mission_type == mav.MAV_MISSION_TYPE_ALL and self.plans is not None:
            self.plans.clear(mav.MAV_MISSION_TYPE_FENCE)
            self.plans.clear(mav.MAV_MISSION_TYPE_RALLY)
        self._ack(reply, target, mav.MAV_MISSION_ACCEPTED, mission_type)

    def poll(self, now: float) -> None:
        """Upload timers: re-request the expected item, or give up."""
        if self.plans is not None:
            self.plans.poll(now)
        up = self._upload
        if up is None:
            return
        if not up.retry.overdue(now):
            return
        if not up.retry.send(now):
            self._upload = None
            self.counters["failed_uploads"] += 1
            self._statustext(mav.MAV_SEVERITY_WARNING,
                             f"mission upload timed out waiting for item {len(up.items)}")
            self._ack(up.reply, up.target, mav.MAV_MISSION_OPERATION_CANCELLED, mav.MAV_MISSION_TYPE_MISSION)
        else:
            self.counters["re_requests"] += 1
            self._send_request(up)

    def next_deadline(self) -> float | None:
        up = self._upload
        mine = None if up is None else up.retry.deadline
        theirs = None if self.plans is None else self.plans.next_deadline()
        return theirs if mine is None else mine if theirs is None else min(mine, theirs)
