"""A loopback relay on the link between plant and companion, for tests that watch or tamper with what crosses it."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import socket
import time


class LinkProxy:
    """A loopback relay on the link between plant and companion (the plant's ``--companion`` points at ``port``):
    each plant datagram goes to :meth:`from_plant`, each companion datagram to :meth:`from_companion`, which forward
    them unchanged unless a subclass does otherwise. The receive loop is bounded (300 s) whatever the test does."""

    def __init__(self, companion_port: int) -> None:
        import threading

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.companion = ("127.0.0.1", companion_port)
        self.plant: tuple[str, int] | None = None
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def from_plant(self, data: bytes) -> None:
        self.sock.sendto(data, self.companion)

    def from_companion(self, data: bytes) -> None:
        if self.plant is not None:
            self.sock.sendto(data, self.plant)

    def _run(self) -> None:
        deadline = time.monotonic() + 300.0
        while not self.stop.is_set() and time.monotonic() < deadline:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            if addr == self.companion:
                self.from_companion(data)
            else:
                self.plant = addr
                self.from_plant(data)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        self.sock.close()
