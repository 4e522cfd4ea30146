"""The companion's MAVLink link to the vehicle: one UDP socket under asyncio, pymavlink for the frames.

Connection strings as pymavlink spells them: ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` (listen; answer the vehicle
at the address its packets come from; the default, ``udpin:0.0.0.0:14540``, is PX4's offboard port) and
``udpout:HOST:PORT`` (send to HOST:PORT). A datagram may hold several frames (the plant sends its per-period state
triple in one); each decoded message is handed to the callback at once, in the datagram's receive callback, so
the control answer never waits behind another task. Frames that do not decode are counted and dropped.

With a signing key (``--signing-key``) every frame out is signed (MAVLink 2 signing, the hand-packed answer too)
and every frame in must be signed with that key and newer than its stream's last timestamp; the rest are counted
(``rx_rejected_unsigned``) and dropped, so nobody without the key can feed the controller states.

What claims to come from the vehicle's system is handed on only if it comes from the vehicle's component at the
autopilot's address (``vehicle_addr``, which the daemon sets when it accepts the vehicle's HEARTBEAT; a HEARTBEAT
is the one message handed on from anywhere, since a restarted autopilot talks from a new port), and only if its
values pass :func:`companion.wire_checks.invalid_reason`; anything else is counted and dropped. Messages of other
systems (a ground station's, routed by the vehicle) are handed on unchecked for the daemon to ignore or answer.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from companion.wire_checks import invalid_reason
from mavframe import FrameDecoder, FramePacker, install_signature_check
from mavframe.connection import LinkError, parse_url
from mavframe.dialect import mavlink

log = logging.getLogger(__name__)

Address = tuple[str, int]
MessageHandler = Callable[[Any, float], None]  # (message, perf_counter at receipt)
FrameHandler = Callable[[int, int, Any, float], None]  # (msgid, sysid, values in wire order, perf_counter)
SIGNING_EPOCH = 1420070400  # 2015-01-01, the origin of MAVLink signing timestamps (10 us units)


@dataclass
class LinkStats:
    rx_datagrams: int = 0
    rx_messages: int = 0
    rx_bad: int = 0
    rx_rejected_unsigned: int = 0  # unsigned, wrongly signed or replayed while signing is on
    rx_polled: int = 0  # datagrams read by poll_until rather than the event loop's wake-up
    rx_foreign: int = 0  # claimed the vehicle's system but not from its component at its address: dropped
    rx_invalid: int = 0  # a value that fails companion.wire_checks: dropped
    rx_errors: int = 0  # a handler raised (logged; the rest of the datagram is still handled)
    tx_messages: int = 0
    tx_errors: int = 0


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: MavLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.link._received(data, addr, time.perf_counter())

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable while the vehicle is down
        log.debug("link error: %s", exc)


class MavLink:
    """``async with MavLink(url, ...) as link``: the socket is open inside the block and closed after it."""

    def __init__(self, url: str, system_id: int, component_id: int, on_message: MessageHandler,
                 vehicle_system: int = 1, fast_messages: tuple[Any, ...] = (),
                 on_frame: FrameHandler | None = None, signing_key: bytes | None = None,
                 vehicle_component: int = 1) -> None:
        """``fast_messages`` (pymavlink message classes) are decoded by hand (:mod:`mavframe`) when a datagram holds
        only those, and handed to ``on_frame`` as wire-order values instead of to ``on_message``."""
        self.mode, self.host, self.port = parse_url(url)
        self.url = url
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.signed = signing_key is not None
        self._signing: Any = None
        if signing_key is not None:
            sg = self.mav.signing
            sg.secret_key = signing_key
            sg.link_id = 0
            sg.sign_outgoing = True
            sg.timestamp = int((time.time() - SIGNING_EPOCH) * 1e5)
            sg.allow_unsigned_callback = lambda _mav, _msgid: False
            install_signature_check(self.mav)
            self._signing = sg
        self.on_message = on_message
        self.vehicle_system = vehicle_system
        self.vehicle_component = vehicle_component
        self.vehicle_addr: Address | None = None  # the autopilot's address (see the module docstring)
        self.vehicle_heard = -float("inf")  # perf_counter of the last frame handed on from the vehicle
        self.rx_addr: Address | None = None  # where the datagram being handled came from
        self._called: Address | None = None  # udpout: the vehicle's address, resolved
        self.peer: Address | None = (self.host, self.port) if self.mode == "udpout" else None
        self.stats = LinkStats()
        self._fast = FrameDecoder(fast_messages) if fast_messages and on_frame is not None else None
        self.on_frame = on_frame
        self._actuators = FramePacker(mavlink.MAVLink_hil_actuator_controls_message, system_id, component_id)
        self._transport: asyncio.DatagramTransport | None = None
        self._sock: socket.socket | None = None
        self._poll_end = 0.0
        self._polling = False

    async def __aenter__(self) -> MavLink:
        loop = asyncio.get_running_loop()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if self.mode == "udpin":
                # no SO_REUSEADDR (pymavlink sets it): a second companion on the port must fail, not share it
                sock.bind((self.host, self.port))
            else:
                sock.bind(("0.0.0.0", 0))
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise LinkError(f"connection {self.url!r}: cannot open the socket: {exc}") from None
        self._sock = sock
        if self.mode == "udpout":  # the address replies come from (a host name resolved, as the kernel sends)
            try:
                self._called = (socket.gethostbyname(self.host), self.port)
            except OSError:
                self._called = (self.host, self.port)
        transport, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self), sock=sock)
        self._transport = transport
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        # give the transport's close callback a turn so the socket is really closed when we leave
        await asyncio.sleep(0)

    @property
    def local_address(self) -> Address | None:
        return self._sock.getsockname() if self._sock is not None else None

    def _received(self, data: bytes, addr: Address, t_recv: float) -> None:
        self.stats.rx_datagrams += 1
        frames = self._fast.decode(data, self._signing) if self._fast is not None else None
        if frames is not None:
            assert self.on_frame is not None
            self.rx_addr = addr
            for f in frames:
                self.stats.rx_messages += 1
                if f.sysid == self.vehicle_system:
                    if f.compid != self.vehicle_component or addr != self.vehicle_addr:
                        self.stats.rx_foreign += 1
                        continue
                    self.vehicle_heard = t_recv
                try:
                    self.on_frame(f.msgid, f.sysid, f.values, t_recv)
                except Exception:  # as below: one frame that cannot be handled must not cost the others
                    self.stats.rx_errors += 1
                    log.exception("error handling message %d from %s", f.msgid, addr)
            return
        rejected = self.mav.signing.reject_count
        try:
            msgs = self.mav.parse_buffer(data)
        except Exception as exc:
            self.stats.rx_bad += 1
            log.debug("undecodable datagram from %s: %s", addr, exc)
            return
        finally:
            # A frame never spans datagrams: what one datagram left unparsed must not be completed by the next
            # (from another sender, a frame stitched from both would carry the next one's address).
            mav = self.mav
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            mav.have_prefix_error = False
            # one frame that fails its signature also comes out as BAD_DATA: count it as rejected, not as bad
            rejected = self.mav.signing.reject_count - rejected
            self.stats.rx_rejected_unsigned += rejected
        if not msgs:
            return
        self.rx_addr = addr
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                if rejected:
                    rejected -= 1
                else:
                    self.stats.rx_bad += 1
                continue
            self.stats.rx_messages += 1
            if msg.get_srcSystem() == self.vehicle_system and kind != "HEARTBEAT":
                if msg.get_srcComponent() != self.vehicle_component or addr != self.vehicle_addr:
                    self.stats.rx_foreign += 1
                    log.debug("dropped %s claiming system %d component %d from %s", kind, msg.get_srcSystem(),
                              msg.get_srcComponent(), addr)
                    continue
                self.vehicle_heard = t_recv
            reason = invalid_reason(msg)
            if reason is not None:
                self.stats.rx_invalid += 1
                log.debug("dropped a message from %s: %s", addr, reason)
                continue
            try:
                self.on_message(msg, t_recv)
            except Exception:  # one message that cannot be handled must not cost the rest of the datagram
                self.stats.rx_errors += 1
                log.exception("error handling %s from %s", kind, addr)

    def adopt_vehicle_address(self, silent_s: float) -> bool:
        """The vehicle's HEARTBEAT came from ``rx_addr``: make that the autopilot's address (and, listening, where
        answers go) unless another address is the vehicle's and was heard less than ``silent_s`` ago (the
        daemon's link timeout: a restarted autopilot's old address falls silent; a third party repeating its
        heartbeat does not silence it). Calling (udpout), the vehicle is the address called, nobody else."""
        addr = self.rx_addr
        if addr == self.vehicle_addr:
            self.vehicle_heard = time.perf_counter()
            return True
        if self.mode == "udpout" and addr != self._called:  # calling, the vehicle is the address we call
            self.stats.rx_foreign += 1
            return False
        if self.vehicle_addr is not None and time.perf_counter() - self.vehicle_heard < silent_s:
            self.stats.rx_foreign += 1
            return False
        self.vehicle_addr = addr
        self.vehicle_heard = time.perf_counter()
        if self.mode == "udpin":
            self.peer = addr
        return True

    def poll_until(self, end: float) -> None:
        """Read the socket on every turn of the event loop, without sleeping in epoll, until ``end`` (perf_counter).

        A process asleep in epoll is woken tens of microseconds after its datagram arrives, which is most of a
        lockstep period; while a turn of the loop has a callback ready, asyncio polls with a zero timeout instead.
        Other tasks still run between turns. The datagram endpoint keeps reading too (whichever reads first wins).
        """
        self._poll_end = end
        if not self._polling and self._sock is not None:
            self._polling = True
            asyncio.get_running_loop().call_soon(self._poll)

    def _poll(self) -> None:
        sock = self._sock
        if sock is None or self._transport is None:
            self._polling = False
            return
        try:
            data, addr = sock.recvfrom(65535)
        except OSError:  # nothing yet (BlockingIOError), or an ICMP error the endpoint reports itself
            data = None
        now = time.perf_counter()
        if data is not None:
            self.stats.rx_polled += 1
            self._received(data, addr, now)
        if now < self._poll_end:
            asyncio.get_running_loop().call_soon(self._poll)
        else:
            self._polling = False

    def send_actuator_controls(self, time_usec: int, controls: tuple[float, ...], mode: int, flags: int) -> bool:
        """``HIL_ACTUATOR_CONTROLS``, packed by hand (the same bytes as pymavlink's ``pack``, tested)."""
        if self._transport is None or self.peer is None:
            return False
        mav = self.mav
        try:
            if self._signing is not None:
                buf = self._actuators.signed_frame(self._signing, mav.seq, time_usec, flags, *controls, mode)
            else:
                buf = self._actuators.frame(mav.seq, time_usec, flags, *controls, mode)
        except (struct.error, TypeError) as exc:  # a bad value must not take the loop down
            self.stats.tx_errors += 1
            log.warning("cannot send HIL_ACTUATOR_CONTROLS: %s", exc)
            return False
        self._transmit(buf)
        return True

    def send(self, msg: Any) -> bool:
        """Pack and send one message to the vehicle; False if there is nowhere to send it yet."""
        if self._transport is None or self.peer is None:
            return False
        try:
            self._transmit(msg.pack(self.mav))
        except (OSError, ValueError, TypeError) as exc:  # a bad value must not take the loop down
            self.stats.tx_errors += 1
            log.warning("cannot send %s: %s", msg.get_type(), exc)
            return False
        return True

    def _transmit(self, buf: bytes) -> None:
        """One packed frame to the vehicle, and the bookkeeping pymavlink's own ``send`` does (``pack`` does not
        advance the sequence number)."""
        assert self._transport is not None and self.peer is not None
        mav = self.mav
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        self._transport.sendto(buf, self.peer)
        self.stats.tx_messages += 1
