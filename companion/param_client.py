"""The companion's parameter client (MAVLink parameter protocol, the setting side): the MQTT commands
``inject_fault`` and ``clear_fault`` become ``PARAM_SET``s of the vehicle's ``SIM_FAULT_*`` parameters.

Each value is re-sent until the vehicle's ``PARAM_VALUE`` for that name confirms it (at most
``PARAM_RETRIES`` sends, ``PARAM_TIMEOUT_S`` each), in order; a value the vehicle kept different (rounded to
float32) is an error. One command at a time (two at once would wait for the same ``PARAM_VALUE``), and at most
``MAX_PARAM_COMMANDS_PENDING`` waiting: beyond that the daemon refuses rather than queue without bound. Every
``PARAM_VALUE`` heard (answers, the vehicle's own announcements) is handed to :meth:`ParamClient.feed`; the last
``SIM_FAULT_*`` values are the vehicle's fault as the companion knows it (telemetry's ``fault``).
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Coroutine
from typing import Any

import numpy as np

from mavframe.dialect import mavlink
from mavframe.retransmission import Retransmission

PARAM_TIMEOUT_S = 0.5
PARAM_RETRIES = 3  # sends in all
# inject_fault/clear_fault waiting for the vehicle (one at a time, each up to 4 x 3 x 0.5 s when it does not
# answer): beyond this many, refuse rather than queue without bound
MAX_PARAM_COMMANDS_PENDING = 8
# what the companion reads from a new vehicle, so telemetry knows its fault
FAULT_PARAMS = ("SIM_FAULT_KIND", "SIM_FAULT_GAMMA", "SIM_FAULT_T", "SIM_FAULT_MOT")

Event = Callable[..., None]


class ParamClient:
    def __init__(self, send: Callable[[Any], object], target_system: int, target_component: int,
                 event: Event) -> None:
        self.send = send
        self.target = (target_system, target_component)
        self.event = event
        self.fault: dict[str, float] = {}  # SIM_FAULT_* as the vehicle last said
        self.pending = 0
        self._waiters: dict[str, asyncio.Future[float]] = {}
        self._lock = asyncio.Lock()

    @property
    def busy(self) -> bool:
        return self.pending >= MAX_PARAM_COMMANDS_PENDING

    def request_fault_params(self) -> None:
        for name in FAULT_PARAMS:
            self.send(mavlink.MAVLink_param_request_read_message(*self.target, name.encode(), -1))

    def feed(self, name: str, value: float) -> None:
        """A PARAM_VALUE of the vehicle (decoded)."""
        if name.startswith("SIM_FAULT_"):
            self.fault[name] = value
        fut = self._waiters.pop(name, None)
        if fut is not None and not fut.done():
            fut.set_result(value)

    def submit(self, values: dict[str, float], done_event: str, ident: object) -> Coroutine[Any, Any, None]:
        """The command, counted as pending from now; the daemon runs the coroutine as a task."""
        self.pending += 1
        return self._in_turn(values, done_event, ident)

    async def _in_turn(self, values: dict[str, float], done_event: str, ident: object) -> None:
        try:
            async with self._lock:
                await self._set(values, done_event, ident)
        finally:
            self.pending -= 1

    async def _set(self, values: dict[str, float], done_event: str, ident: object) -> None:
        loop = asyncio.get_running_loop()
        confirmed: dict[str, float] = {}
        for name, value in values.items():
            msg = mavlink.MAVLink_param_set_message(*self.target, name.encode(), value,
                                                    mavlink.MAV_PARAM_TYPE_REAL32)
            retry = Retransmission(PARAM_TIMEOUT_S, PARAM_RETRIES - 1)
            while retry.send(loop.time()):
                fut: asyncio.Future[float] = loop.create_future()
                self._waiters[name] = fut
                self.send(msg)
                try:
                    async with asyncio.timeout(retry.left(loop.time())):  # not wait_for: see mission_download
                        confirmed[name] = await fut
                    break
                except TimeoutError:
                    continue
                finally:
                    self._waiters.pop(name, None)
            else:
                self.event("error", source="param", message=f"no PARAM_VALUE for {name} after {PARAM_RETRIES} "
                           f"PARAM_SETs ({PARAM_TIMEOUT_S:g} s each)", id=ident)
                return
            if not math.isclose(confirmed[name], float(np.float32(value)), rel_tol=0, abs_tol=1e-6 * max(1, value)):
                self.event("error", source="param", message=f"the vehicle kept {name} = {confirmed[name]:g} "
                           f"(asked {value:g})", id=ident)
                return
        self.event(done_event, params=confirmed, id=ident)
