"""The floor under a lockstep flight: one UDP datagram there and back between two processes on loopback.

Three ways of waiting for the datagram, measured in the same run: a blocking ``recvfrom`` (the kernel puts the
process to sleep and wakes it), ``select`` then ``recvfrom`` (what the plant's loop did), and a bounded poll (a
non-blocking ``recvfrom`` in a loop, then ``select`` after ``--poll-us``), which is what the plant and the
companion now do in lockstep. The ratio blocking / polling is the wake-up cost that polling saves per period.

    .venv/bin/python benchmarks/bench_pingpong.py [--round-trips 20000] [--size 200] [--poll-us 2000]
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import time


def _pair() -> tuple[socket.socket, socket.socket]:
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    return a, b


def _receiver(mode: str, poll_s: float):
    def blocking(s: socket.socket) -> tuple[bytes, object]:
        return s.recvfrom(2048)

    def selecting(s: socket.socket) -> tuple[bytes, object]:
        select.select([s], [], [], 5.0)
        return s.recvfrom(2048)

    def polling(s: socket.socket) -> tuple[bytes, object]:
        end = time.perf_counter() + poll_s
        while True:
            try:
                return s.recvfrom(2048)
            except BlockingIOError:
                if time.perf_counter() > end:
                    select.select([s], [], [], 5.0)

    return {"blocking": blocking, "select": selecting, "poll": polling}[mode]


def round_trip_us(mode: str, n: int, size: int, poll_s: float) -> float:
    a, b = _pair()
    # no socket timeout: CPython would poll() before every recvfrom, which is the very wake-up being measured
    for s in (a, b):
        s.setblocking(mode != "poll")
    rx = _receiver(mode, poll_s)
    payload = b"x" * size
    pid = os.fork()
    if pid == 0:  # the echo peer
        try:
            for _ in range(n):
                data, addr = rx(b)
                b.sendto(data, addr)
        finally:
            os._exit(0)
    try:
        peer = b.getsockname()
        t0 = time.perf_counter()
        for _ in range(n):
            a.sendto(payload, peer)
            rx(a)
        return (time.perf_counter() - t0) / n * 1e6
    finally:
        os.waitpid(pid, 0)
        a.close()
        b.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--round-trips", type=int, default=20000)
    p.add_argument("--size", type=int, default=200, help="datagram bytes (the state triple is about 120)")
    p.add_argument("--poll-us", type=float, default=2000.0)
    a = p.parse_args()
    signal.alarm(300)  # the blocking receives have no timeout: a lost datagram must not hang the run forever
    res = {m: round_trip_us(m, a.round_trips, a.size, a.poll_us * 1e-6) for m in ("blocking", "select", "poll")}
    base = res["blocking"]
    for m, us in res.items():
        print(f"{m:9s} {us:8.1f} us per round trip   {base / us:5.2f}x the blocking baseline")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
