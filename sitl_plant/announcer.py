"""What the vehicle says: messages to every link or to the ground's, STATUSTEXTs (MAVLink 2 chunks past 50
characters) and rate-limited refusals.

Who hears what: an event of the vehicle (a crash, a failsafe, a mode entered, a fault's onset, the mission's end)
concerns everyone and goes to every link; a refusal answers one request and goes to its sender only, through
its link's token bucket (docs/plant.md, "Who hears a STATUSTEXT")."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from mavframe.dialect import mavlink as mav
from mavframe.statustext import chunks as statustext_chunks
from mavframe.vehicle_events import event_message
from quadrotor.protocol import VehicleEvent
from sitl_plant.links import Address, Link
from sitl_plant.rate_limit import TokenBucket

log = logging.getLogger("sitl_plant")

class Announcer:
    def __init__(self, links: list[Link], companion: Link) -> None:
        self.links = links
        self.companion = companion
        self.refusals: dict[str, TokenBucket] = {}  # per link: a flood on one link leaves the others' refusals told
        self.requester: tuple[Link, Address] | None = None  # the sender of the message being handled
        self._statustext_id = 0
        self.time_us: Callable[[Link], int] = lambda link: 0  # each link's clock (the autopilot sets it)
        self.said: Callable[[int, str], None] | None = None  # told every text (the flight log's logged strings)

    def broadcast(self, msg: Any) -> None:
        for lk in self.links:
            lk.send(msg)

    def ground_links(self) -> list[Link]:
        return [lk for lk in self.links if lk is not self.companion]

    def statustext(self, severity: int, text: str, to: tuple[Link, Address] | None = None,
                   event: VehicleEvent | None = None) -> None:
        """Tell every link, or only ``to`` (the link and address of the peer a refusal answers). An ``event`` goes
        to every link right after the text, machine-readable (mavframe.vehicle_events), on each link's clock."""
        log.log(logging.ERROR if severity <= mav.MAV_SEVERITY_ERROR else
                logging.WARNING if severity <= mav.MAV_SEVERITY_WARNING else logging.INFO, "%s", text)
        if self.said is not None:
            self.said(severity, text)
        send = self.broadcast if to is None else (lambda msg: to[0].send(msg, to[1]))
        parts = statustext_chunks(text.encode("ascii", "replace"))
        if len(parts) == 1:
            send(mav.MAVLink_statustext_message(severity, parts[0], 0, 0))
        else:  # MAVLink 2 chunking: one id, chunk_seq 0..
            self._statustext_id = self._statustext_id % 65535 + 1
            for i, c in enumerate(parts):
                send(mav.MAVLink_statustext_message(severity, c, self._statustext_id, i))
        if event is not None and to is None:
            for lk in self.links:
                lk.send(event_message(mav, event, self.time_us(lk) // 1000))

    @contextmanager
    def answering(self, link: Link, addr: Address) -> Iterator[None]:
        """While a received message is handled: the refusals it causes go back to ``addr`` on ``link``."""
        self.requester = (link, addr)
        try:
            yield
        finally:
            self.requester = None

    def refuse(self, text: str, link: Link | None = None, addr: Address | None = None) -> None:
        """A refused request, told to its sender only (``link``/``addr``, else the message being handled) and
        rate-limited per link (anyone can send requests)."""
        to = (link, addr) if link is not None and addr is not None else self.requester
        bucket = self.refusals.setdefault(to[0].name if to is not None else "", TokenBucket())
        if bucket.take():
            self.statustext(mav.MAV_SEVERITY_WARNING, text, to)
        else:
            log.debug("refusal not told (rate limit): %s", text)
