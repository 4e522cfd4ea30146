"""Mission download from the vehicle, as a companion does it from a real autopilot (asyncio, no threads).

The exchange is :class:`mavframe.mission_protocol.Download` (the devguide's download direction, its timeouts and
re-sends, shared with the ground station); this adapter feeds it from a queue and sleeps until its deadline.
A download that cannot complete raises :class:`MissionDownloadError` (the vehicle's error ``MISSION_ACK`` one of
its kind, :class:`~mavframe.mission_protocol.MissionRejectedError`).

The downloader does not own the link: the daemon passes every mission message to :meth:`MissionDownloader.feed`
and gives it a ``send`` function, so anything with a message pump can reuse it.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from mavframe.dialect import mavlink
from mavframe.mission_protocol import DOWNLOAD_TYPES, MISSION, Download, MissionTransferError, Timeouts
from quadrotor.mission import MissionItem

MissionDownloadError = MissionTransferError
DownloadTimeouts = Timeouts


class MissionDownloader:
    def __init__(self, send: Callable[[Any], object], target_system: int, target_component: int,
                 timeouts: Timeouts | None = None) -> None:
        self.send = send
        self.target_system = target_system
        self.target_component = target_component
        self.timeouts = timeouts or Timeouts()
        self._queue: asyncio.Queue[Any] | None = None
        self.requests_sent = 0
        self.timeouts_seen = 0

    @property
    def active(self) -> bool:
        return self._queue is not None

    def feed(self, msg: Any) -> bool:
        """Offer a received message; True if a running download took it."""
        if self._queue is None or msg.get_type() not in DOWNLOAD_TYPES:
            return False
        if msg.get_srcSystem() != self.target_system or msg.get_srcComponent() != self.target_component:
            return False
        if getattr(msg, "mission_type", MISSION) != MISSION:
            return False
        self._queue.put_nowait(msg)
        return True

    async def download(self) -> list[MissionItem]:
        if self._queue is not None:
            raise MissionDownloadError("a download is already running")
        queue: asyncio.Queue[Any] = asyncio.Queue()
        self._queue = queue
        loop = asyncio.get_running_loop()
        d = Download(mavlink, (self.target_system, self.target_component), self.timeouts)
        try:
            out = d.start(loop.time())
            while True:
                for m in out:
                    self.send(m)
                if d.done:
                    return d.items
                try:
                    # asyncio.timeout, not wait_for: 3.11's wait_for returns a result that is ready as the task is
                    # cancelled and swallows the cancellation (a companion then outlived its SIGTERM)
                    async with asyncio.timeout(max(d.deadline - loop.time(), 0.0)):
                        msg = await queue.get()
                except TimeoutError:
                    out = d.on_timeout(loop.time())
                    continue
                out = d.on_message(msg, loop.time())
        finally:
            self._queue = None
            self.requests_sent += d.requests_sent
            self.timeouts_seen += d.timeouts_seen
