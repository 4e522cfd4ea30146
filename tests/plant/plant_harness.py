"""The plant tests' harness: a real ``python -m sitl_plant`` on free loopback UDP ports, and pymavlink peers
(ground station, companion) on plain sockets, every wait bounded."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import signal
import socket
import subprocess
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from quadrotor.protocol import EVENT_VALUE_NAME

# The first start compiles the numba kernels: on a fresh clone, with another pytest-xdist worker compiling beside it
# on a loaded machine, that was seen to take more than 30 s.
START_TIMEOUT_S = 120.0


class Peer:
    """A MAVLink peer on one UDP socket: learns the plant's address from the first datagram it gets."""

    def __init__(self, port: int = 0, sysid: int = 255, compid: int = 190, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", port))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.link_id = 7
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.remote: tuple[str, int] | None = None
        self.inbox: deque[Any] = deque()
        self.received: list[Any] = []  # everything, for tests that look back

    def close(self) -> None:
        self.sock.close()

    def pack(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return buf

    def send(self, msg: Any, addr: tuple[str, int] | None = None) -> None:
        self.send_raw(self.pack(msg), addr)

    def send_raw(self, buf: bytes, addr: tuple[str, int] | None = None) -> None:
        target = addr or self.remote
        assert target is not None, "the plant's address is not known yet"
        self.sock.sendto(buf, target)

    def _pump(self, timeout: float) -> bool:
        self.sock.settimeout(max(1e-4, timeout))
        try:
            data, addr = self.sock.recvfrom(65535)
        except (TimeoutError, BlockingIOError):
            return False
        self.remote = addr
        msgs = self.mav.parse_buffer(data) or []
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        for m in msgs:
            if m.get_type() not in ("BAD_DATA", "UNKNOWN"):
                self.inbox.append(m)
                self.received.append(m)
        return True

    def recv(self, timeout: float = 1.0) -> Any | None:
        end = time.monotonic() + timeout
        while not self.inbox:
            left = end - time.monotonic()
            if left <= 0 or (not self._pump(left) and time.monotonic() >= end):
                return None
        return self.inbox.popleft()

    def expect(self, types: str | tuple[str, ...], timeout: float = 5.0,
               cond: Callable[[Any], bool] | None = None) -> Any:
        types = (types,) if isinstance(types, str) else types
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {'/'.join(types)} within {timeout} s")
            m = self.recv(left)
            if m is not None and m.get_type() in types and (cond is None or cond(m)):
                return m

    def find(self, types: str | tuple[str, ...], cond: Callable[[Any], bool] | None = None) -> list[Any]:
        """Messages already received (including ones ``expect`` skipped over)."""
        types = (types,) if isinstance(types, str) else types
        return [m for m in self.received if m.get_type() in types and (cond is None or cond(m))]

    def texts(self) -> list[tuple[int, str]]:
        """Every STATUSTEXT received so far, chunks (MAVLink 2 id / chunk_seq) joined: (severity, text)."""
        out: list[tuple[int, str]] = []
        parts: dict[int, list[str]] = {}
        for m in self.find("STATUSTEXT"):
            if m.id == 0:
                out.append((m.severity, m.text))
                continue
            parts.setdefault(m.id, []).append(m.text)
            if len(m.text) < 50:
                out.append((m.severity, "".join(parts.pop(m.id))))
        return out

    def events(self) -> list[int]:
        """The codes of the vehicle's events received so far (NAMED_VALUE_INT EVENT; quadrotor.protocol)."""
        return [int(m.value) for m in self.find("NAMED_VALUE_INT", lambda m: m.name == EVENT_VALUE_NAME)]

    def expect_text(self, prefix: str, timeout: float = 5.0) -> tuple[int, str]:
        end = time.monotonic() + timeout
        while True:
            hits = [t for t in self.texts() if t[1].startswith(prefix)]
            if hits:
                return hits[-1]
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no STATUSTEXT {prefix!r}... within {timeout} s; got {self.texts()}")
            self.recv(min(left, 0.05))

    def collect(self, duration: float) -> list[Any]:
        out = []
        end = time.monotonic() + duration
        while (left := end - time.monotonic()) > 0:
            m = self.recv(left)
            if m is not None:
                out.append(m)
        return out

    def poll(self) -> None:
        """Take in whatever has arrived, without waiting (it lands in ``received`` and the inbox)."""
        while self._pump(0.0):
            pass

    def drain(self) -> None:
        self.inbox.clear()
        while self._pump(0.0):
            pass
        self.inbox.clear()

    # protocol helpers ----------------------------------------------------------------------------------------
    def flight_t0_ms(self) -> int:
        """The boot time (ms) of the last flight's start, from the vehicle's FLIGHT_T0: ground time stamps minus
        this are mission time."""
        t0 = [m.value for m in self.find("NAMED_VALUE_INT") if m.name == "FLIGHT_T0"]
        assert t0, "no FLIGHT_T0 received"
        return int(t0[-1])

    def command(self, cmd: int, *params: float, timeout: float = 5.0) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        return self.expect("COMMAND_ACK", timeout, cond=lambda m: m.command == cmd)


@dataclass
class PlantProcess:
    proc: subprocess.Popen[bytes]
    gcs: Peer
    comp: Peer
    log_path: Path
    args: list[str]
    peers: list[Peer] = field(default_factory=list)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                return self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
                raise AssertionError(f"plant did not stop within {timeout} s after signal {sig}") from None
        return self.proc.returncode


