"""MAVLink links: one UDP socket per endpoint, every peer answered at the address its packets come from.

Connection strings as pymavlink spells them: ``udpout:HOST:PORT`` (send to HOST:PORT from an ephemeral port; also
answer whoever else writes to that port), ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` (listen; answer each peer at
its source address, so two ground stations on one port both work). Each link has its own pymavlink parser and
sequence number; with a signing key every outgoing frame is signed and unsigned or badly signed incoming frames
are rejected and counted. Every packet in and out goes to the tlog.
"""

from __future__ import annotations

import logging
import socket
import struct
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

from mavframe import install_signature_check
from mavframe import signing_key as _signing_key
from mavframe.connection import LinkError, parse_url
from mavframe.dialect import mavlink
from sitl_plant.framing import split_frames
from sitl_plant.tlog import Tlog

log = logging.getLogger(__name__)

Address = tuple[str, int]
MAX_PEERS = 8
_SIGNING_EPOCH = 1420070400  # 2015-01-01, the MAVLink signing timestamp origin


@dataclass
class LinkStats:
    rx_datagrams: int = 0
    rx_packets: int = 0
    rx_bad: int = 0  # bad CRC, bad framing, undecodable
    rx_rejected_unsigned: int = 0  # unsigned or wrongly signed while signing is on
    tx_packets: int = 0
    tx_errors: int = 0


def signing_key(text: str) -> bytes:
    """64 hex digits -> the 32-byte key itself; ``@PATH`` -> the key in that file; anything else is a passphrase,
    hashed with SHA-256 as MAVProxy's ``signing setup`` does."""
    try:
        return _signing_key(text)
    except ValueError as e:
        raise LinkError(str(e)) from None


# Linux's SO_TIMESTAMPNS (asm-generic, x86 and arm alike); the socket module does not export it.
SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@qq")
_CMSG_SPACE = socket.CMSG_SPACE(_TIMESPEC.size)


class Link:
    def __init__(self, name: str, url: str, sysid: int, compid: int, link_id: int, key: bytes | None = None,
                 tlog: Tlog | None = None) -> None:
        self.name = name
        self.url = url
        self.mode, host, port = parse_url(url)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.target: Address | None = None
        try:
            if self.mode == "udpin":
                self.sock.bind((host, port))  # no SO_REUSEADDR: a port already taken is an error, not a silent share
            else:
                self.target = (socket.gethostbyname(host), port)
                self.sock.bind(("0.0.0.0" if self.target[0] != "127.0.0.1" else "127.0.0.1", 0))
        except OSError as e:
            self.sock.close()
            raise LinkError(f"link {url!r}: {e.strerror or e}") from None
        self.sock.setblocking(False)
        self.peers: OrderedDict[Address, float] = OrderedDict()
        if self.target is not None:
            self.peers[self.target] = float("inf")  # the udpout target is always a peer
        self.mav = mavlink.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        self.signed = key is not None
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.link_id = link_id
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - _SIGNING_EPOCH) * 1e5)
            self.mav.signing.allow_unsigned_callback = lambda _mav, _msgid: False
            install_signature_check(self.mav)
        self.tlog = tlog
        self.stats = LinkStats()
        self._stamped = False
        # when the last datagram reached the socket (time.monotonic): the kernel's stamp with stamp_arrivals(),
        # else when it was read
        self.rx_monotonic = 0.0

    def stamp_arrivals(self) -> bool:
        """Have the kernel stamp each datagram's arrival (SO_TIMESTAMPNS), so a delay measured from it does not
        include how late this process woke to read it. False where the option is not available."""
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        except OSError:
            return False
        self._stamped = True
        return True

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def local_address(self) -> Address:
        return self.sock.getsockname()  # type: ignore[no-any-return]

    def close(self) -> None:
        self.sock.close()

    # -- receive -----------------------------------------------------------------------------------------------
    def recv(self) -> tuple[bytes, Address] | None:
        try:
            if self._stamped:
                data, anc, _flags, addr = self.sock.recvmsg(65535, _CMSG_SPACE)
            else:
                data, addr = self.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:  # e.g. ICMP port unreachable reported on the socket: not a datagram
            return None
        self.stats.rx_datagrams += 1
        mono = time.monotonic()
        self.rx_monotonic = mono
        if self._stamped:
            for level, kind, cdata in anc:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(cdata) >= _TIMESPEC.size:
                    sec, nsec = _TIMESPEC.unpack_from(cdata)
                    # the stamp is on the wall clock: carry its age over to the monotonic one
                    self.rx_monotonic = mono - max(0.0, time.time() - (sec + nsec * 1e-9))
        return data, addr

    def note_peer(self, addr: Address) -> None:
        if addr in self.peers:
            if self.peers[addr] != float("inf"):
                self.peers[addr] = time.monotonic()
                self.peers.move_to_end(addr)
            return
        self.peers[addr] = time.monotonic()
        while len(self.peers) > MAX_PEERS:
            for a, seen in self.peers.items():
                if seen != float("inf"):
                    del self.peers[a]
                    break

    def parse(self, data: bytes, addr: Address) -> list[Any]:
        """All good messages in one datagram. A MAVLink frame never spans datagrams, so the parser starts empty."""
        mav = self.mav
        sig = mav.signing
        rejected_before = sig.reject_count
        msgs: list[Any] = []
        try:
            got = mav.parse_buffer(data) or []
        except Exception as e:  # pymavlink raises assorted errors on hostile input
            log.debug("%s: undecodable datagram from %s: %s", self.name, addr, e)
            got = []
            self.stats.rx_bad += 1
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        for m in got:
            if m.get_type() == "BAD_DATA":
                self.stats.rx_bad += 1
                continue
            if m.get_type() == "UNKNOWN" or m.get_msgbuf() is None:
                self.stats.rx_bad += 1
                continue
            msgs.append(m)
        rejected = sig.reject_count - rejected_before
        if rejected and self.signed:
            self.stats.rx_rejected_unsigned += rejected
            self.stats.rx_bad -= min(self.stats.rx_bad, rejected)
        if msgs:
            self.stats.rx_packets += len(msgs)
            self.note_peer(addr)
            if self.tlog is not None:
                for m in msgs:
                    self.tlog.write(bytes(m.get_msgbuf()))
        return msgs

    def log_rx_raw(self, data: bytes, addr: Address) -> None:
        """A datagram decoded by a fast path: count it, note the peer, log it."""
        self.stats.rx_packets += 1
        self.note_peer(addr)
        if self.tlog is not None:
            self.tlog.write(data)

    # -- send --------------------------------------------------------------------------------------------------
    def pack(self, msg: Any) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return bytes(buf)

    def send(self, msg: Any, addr: Address | None = None) -> None:
        self.send_raw(self.pack(msg), addr, frames=1)

    def send_raw(self, buf: bytes, addr: Address | None = None, frames: int = 1) -> None:
        """Send a datagram of ``frames`` MAVLink frames to ``addr``, or to every peer."""
        if addr is not None:
            self._sendto(buf, addr)
        else:
            for a in self.peers:
                self._sendto(buf, a)
        self.stats.tx_packets += frames
        if self.tlog is not None:
            if frames == 1:
                self.tlog.write(buf)
            else:
                for f in split_frames(buf):
                    self.tlog.write(f)

    def _sendto(self, buf: bytes, addr: Address) -> None:
        try:
            self.sock.sendto(buf, addr)
        except OSError:  # nobody listening (yet), or a full buffer: UDP loses datagrams anyway
            self.stats.tx_errors += 1
