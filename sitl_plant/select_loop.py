"""The plant's one thread: a ``select`` loop over the links.

Each turn reads what has come (the companion's ``HIL_ACTUATOR_CONTROLS`` by the hand-parsed fast path, the rest
through pymavlink), routes it between the links (``--forward``), hands each message to the service it is for, and
then lets the vehicle do what is due (:meth:`LoopHost.tick`: steps, states, streams, timeouts). Before the select the
companion's socket may be read without sleeping: lockstep's poll for the answer to the state just sent, and in real
time the spin to the next period's slot (sitl_plant/pacing.py). The loop talks to the vehicle through
:class:`LoopHost` only.
"""

from __future__ import annotations

import gc
import logging
import select
import signal
import time
from contextlib import AbstractContextManager
from typing import Any, Protocol

from mavframe import is_signed
from mavframe.dialect import mavlink as mav
from sitl_plant.commands import Commands
from sitl_plant.framing import parse_hil_actuator_controls
from sitl_plant.ftp import FtpServer
from sitl_plant.links import Address, Link
from sitl_plant.log_server import LOG_REQUESTS, LogServer
from sitl_plant.mission_server import MissionServer
from sitl_plant.pacing import Lockstep, RealTime, WallSlots
from sitl_plant.param_service import ParamService
from sitl_plant.routing import Router

log = logging.getLogger("sitl_plant")

DRAIN_BATCH = 512  # datagrams read from one link per turn at most: the other links and the tick get their turn


class LoopHost(Protocol):
    """What the loop serves: the links it reads, the services messages go to, the pacing it polls by."""

    sysid: int
    compid: int
    links: list[Link]
    companion: Link
    clock: Lockstep | RealTime
    slots: WallSlots
    param_service: ParamService
    commands: Commands
    missions: MissionServer
    ftp: FtpServer
    log_server: LogServer

    @property
    def self_paced(self) -> bool: ...  # steps at wall-clock slots (real time, or a failsafe)
    @property
    def stepping(self) -> bool: ...

    def on_controls(self, time_usec: int, controls: tuple[float, ...] | list[float], mode: int,
                    now: float) -> None: ...
    def tick(self, now: float) -> None: ...  # step, send and stream what is due
    def wait_s(self, now: float) -> float: ...  # how long select may sleep
    def close(self) -> None: ...
    def answering(self, link: Link, addr: Address) -> AbstractContextManager[None]: ...  # whom refusals go to


class SelectLoop:
    def __init__(self, host: LoopHost, router: Router | None) -> None:
        self.host = host
        self.router = router
        self.stop = False
        self.errors = 0  # exceptions caught by the loop (a bug; logged)
        self._fds: dict[int, Link] = {}

    def run(self, banner: str) -> None:
        """Until SIGINT/SIGTERM; ``banner`` is logged once the signals are ours (a stop from then on is clean)."""
        def _stop(signum: int, _frame: Any) -> None:
            log.info("signal %d: shutting down", signum)
            self.stop = True

        old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
        # Everything loaded so far (numba, numpy, pymavlink: ~10^5 objects) lives as long as the process; frozen,
        # the cyclic collector no longer walks it, so a full collection in flight costs microseconds, not ms.
        gc.collect()
        gc.freeze()
        self._fds = {lk.fileno(): lk for lk in self.host.links}
        log.info("%s", banner)
        try:
            while not self.stop:
                try:
                    self._turn()
                except Exception:  # a bug must cost one turn of the loop, not the vehicle (the error is logged)
                    self.errors += 1
                    if self.errors <= 10 or self.errors % 1000 == 0:
                        log.exception("error in the plant's loop (%d so far)", self.errors)
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            self.host.close()

    def _turn(self) -> None:
        """One turn of the loop: read what has come, step what is due, send what is due."""
        host = self.host
        fds = self._fds
        now = time.monotonic()
        until = None if host.self_paced else host.clock.poll_until(now)
        if until is not None:
            self._read_companion_until(until, answer_only=True)
            now = time.monotonic()
        slots = host.slots
        if host.self_paced and host.stepping and 0.0 < slots.next - now <= slots.spin_s:
            self._read_companion_until(slots.next, answer_only=False)
            now = time.monotonic()
        try:
            ready, _, _ = select.select(list(fds), [], [], host.wait_s(now))
        except InterruptedError:
            ready = []
        for fd in ready:
            self._drain(fds[fd])
        host.tick(time.monotonic())

    def _read_companion_until(self, until: float, answer_only: bool) -> None:
        """Read the companion's socket without sleeping until ``until`` (time.monotonic) or, with ``answer_only``
        (lockstep), until the answer to the state sent has come. In real time: the spin to the next period's slot."""
        companion = self.host.companion
        monotonic = time.monotonic
        clock = self.host.clock
        while not self.stop and monotonic() < until and (clock.awaiting or not answer_only):
            self._drain(companion)

    def _drain(self, link: Link) -> None:
        fast = link is self.host.companion
        # a signed link's fast path verifies the signature; what fails goes to pymavlink, which rejects and counts it
        signing = link.mav.signing if link.signed else None
        for _ in range(DRAIN_BATCH):
            got = link.recv()
            if got is None:
                return
            data, addr = got
            if fast:
                hac = parse_hil_actuator_controls(data, signing)
                if hac is not None:
                    link.log_rx_raw(data, addr)
                    self.host.on_controls(hac[2], hac[3], hac[4], link.rx_monotonic)
                    continue
            for m in link.parse(data, addr):
                try:
                    if self.router is not None:
                        self._route(link, addr, m)
                    with self.host.answering(link, addr):
                        self._dispatch(link, addr, m)
                except Exception:  # one bad message must not take the vehicle down
                    log.exception("%s: error handling %s from %s", link.name, m.get_type(), addr)

    def _route(self, link: Link, addr: Address, m: Any) -> None:
        assert self.router is not None
        src = (m.get_srcSystem(), m.get_srcComponent())
        self.router.learn(link, addr, *src)
        hops = self.router.hops(link, m.get_type(), src, getattr(m, "target_system", 0),
                                getattr(m, "target_component", 0), self.host.links)
        if not hops:
            return
        frame = bytes(m.get_msgbuf())
        signed = is_signed(frame)
        for lk, to in hops:
            if signed or not lk.signed:
                lk.send_raw(frame, to)

    def _dispatch(self, link: Link, addr: Address, m: Any) -> None:
        host = self.host
        t = m.get_type()
        if t == "HIL_ACTUATOR_CONTROLS":
            if link is host.companion:
                host.on_controls(m.time_usec, m.controls, m.mode, link.rx_monotonic)
        elif t in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            host.param_service.handle(m, link, addr)
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            host.commands.handle(m, link, addr)
        elif t == "SET_MODE":
            host.commands.handle_set_mode(m)
        elif t.startswith("MISSION_"):
            host.missions.handle(m, (link, addr, m.get_srcSystem(), m.get_srcComponent()),
                                 lambda msg: link.send(msg, addr))
        elif t in LOG_REQUESTS:
            host.log_server.handle(m, link, addr)
        elif t == "FILE_TRANSFER_PROTOCOL" and m.target_system == host.sysid \
                and m.target_component in (0, host.compid):
            src = (m.get_srcSystem(), m.get_srcComponent())
            for p in host.ftp.handle(bytes(m.payload), (link.name, addr, *src)):
                link.send(mav.MAVLink_file_transfer_protocol_message(0, *src, p), addr)
