"""The companion's copy of the vehicle's mission: downloaded whenever the session asks (a (re)connection, an
arming, a count that differs, an ack outside a download, an announced upload), retried after a failure, never
fatal. The vehicle owns the mission and its progress (``MISSION_CURRENT``); the companion only follows it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from companion.mission_download import MissionDownloader, MissionDownloadError
from quadrotor.geodetic import Home
from quadrotor.mission import MissionError, MissionItem, Schedule, same_mission, schedule_from_items
from quadrotor.mission_items import is_timed

log = logging.getLogger("companion")

DOWNLOAD_RETRY_S = 1.0


def placeholder_schedule() -> Schedule:
    """No mission: the vehicle's own set-points only (takeoff, hold, land, ...)."""
    return Schedule(np.zeros(1), np.zeros((1, 3)), np.zeros(1))


class MissionSync:
    def __init__(self, home: Home) -> None:
        self.home = home
        self.downloader: MissionDownloader | None = None
        self.items: list[MissionItem] | None = None
        self.schedule: Schedule | None = None
        self.current = (0, 0)  # MISSION_CURRENT (seq, total)
        self.downloads = 0
        self._wanted = asyncio.Event()

    def attach(self, send: Callable[[Any], object], target_system: int, target_component: int) -> None:
        self.downloader = MissionDownloader(send, target_system, target_component)

    def want(self, why: str) -> None:
        log.debug("mission download wanted: %s", why)
        self._wanted.set()

    def feed(self, msg: Any) -> bool:
        """A message a running download takes (True), else False."""
        return self.downloader is not None and self.downloader.feed(msg)

    def on_mission_current(self, seq: int, total: int) -> None:
        self.current = (seq, total)
        if self.items is not None and total != len(self.items):
            self.want("MISSION_CURRENT.total changed")

    async def run(self, link_up: Callable[[], bool], synced: Callable[[Schedule, bool], None],
                  event: Callable[..., None]) -> None:
        """Download when wanted; ``synced(schedule, changed)`` after each download that succeeded (``changed``:
        another non-empty mission than the one held)."""
        while True:
            await self._wanted.wait()
            self._wanted.clear()
            if not link_up() or self.downloader is None:
                continue
            try:
                items = await self.downloader.download()
                # a PX4 mission (not the paper's timed kind) is flown on the vehicle's set-points: no schedule
                schedule = schedule_from_items(items, self.home) if items and is_timed(items) else \
                    placeholder_schedule()
            except Exception as exc:  # whatever went wrong, the loop lives: a download is retried, never fatal
                if not isinstance(exc, MissionDownloadError | MissionError):
                    log.exception("mission download")
                event("error", source="mission", message=str(exc))
                # retry after a pause, or at once when something new asks for a download
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(DOWNLOAD_RETRY_S):  # not wait_for: see mission_download
                        await self._wanted.wait()
                self._wanted.set()
                continue
            if not items:
                self.items, self.schedule = [], schedule
                event("mission_downloaded", count=0, end_time_s=None, changed=True)
                synced(schedule, False)  # the placeholder is set again; a flight cut short may still resume
                continue
            self.downloads += 1
            changed = self.items is None or not same_mission(self.items, items)
            self.items, self.schedule = items, schedule
            event("mission_downloaded", count=len(items), end_time_s=schedule.end_time, changed=changed)
            synced(schedule, changed)
