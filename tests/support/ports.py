"""Free loopback ports for the processes a test starts: the one allocator of the test harnesses.

A port from ``bind(0)`` is ephemeral: once the probing socket closes, the kernel may hand it to any socket that
sends before binding (the plant's own ``udpout`` links start that way), and the process the port was meant for
then fails with "Address already in use" (quadftc/ground/stack_args.py met it). So the tests' ports come from
below the kernel's ephemeral range, which the kernel never hands out by itself, and from a band of their own under
the one ``quadftc fly`` picks its companion port from (``[lo - 12000, lo)``), so a test's port and a port a
``quadftc`` child picks cannot meet either.

Under pytest-xdist each worker (``PYTEST_XDIST_WORKER`` gw0, gw1, ... of ``PYTEST_XDIST_WORKER_COUNT``) draws from
its own slice of the band, so two workers never hand out the same port; within a worker the ports are handed out
in turn (wrapping round its slice), so a port a finished test released is not handed out again soon. Each slice
starts at a random offset, so two pytest sessions on one machine (several checkouts) rarely walk the same ports
at once, and every port is bound once before it is handed out, so one in use is skipped.
"""

from __future__ import annotations

import os
import random
import socket
from pathlib import Path

BAND = 12000  # ports in the tests' band; quadftc fly's own band is the BAND ports just above it


def _ephemeral_low() -> int:
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default


def worker_slice(worker: str | None, count: str | None, low: int) -> range:
    """The ports of one xdist worker (``worker`` like "gw3", ``count`` the number of workers; None outside xdist):
    its share of ``[low - 2 * BAND, low - BAND)``, floored at 1024."""
    n = max(1, int(count)) if count and count.isdigit() else 1
    i = int(worker[2:]) if worker and worker.startswith("gw") and worker[2:].isdigit() else 0
    top = low - BAND
    bottom = max(1024, top - BAND)
    span = (top - bottom) // n
    return range(bottom + (i % n) * span, bottom + (i % n + 1) * span)


_SLICE = worker_slice(os.environ.get("PYTEST_XDIST_WORKER"), os.environ.get("PYTEST_XDIST_WORKER_COUNT"),
                      _ephemeral_low())
_next = random.randrange(len(_SLICE))


def _free(kind: int) -> int:
    global _next
    for _ in range(len(_SLICE)):
        port = _SLICE[_next % len(_SLICE)]
        _next += 1
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        return port
    raise RuntimeError(f"no free loopback port in {_SLICE.start}-{_SLICE.stop - 1}")


def free_udp_port() -> int:
    """A loopback UDP port nothing is bound to, for a process the test starts (or a socket it binds) to take."""
    return _free(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """A loopback TCP port nothing listens on (a broker's, a Dask scheduler's)."""
    return _free(socket.SOCK_STREAM)
