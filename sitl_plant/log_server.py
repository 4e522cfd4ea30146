"""The MAVLink log protocol (mavlink.io/en/services/log.html): the vehicle's ULogs to a ground station that asks, as
PX4's ``mavlink_log_handler`` serves them (QGroundControl's Log Download page, MAVSDK's ``log_files``, MAVProxy's
``log`` module).

- ``LOG_REQUEST_LIST`` (start, end; end 0xFFFF: to the last) -> one ``LOG_ENTRY`` per log in that range: ``id``
  counts from 0, oldest first, as PX4's (MAVSDK needs ``id < num_logs``), ``num_logs``, ``last_log_num`` (the
  newest id), ``time_utc`` (the file's time, s), ``size`` (bytes). Without logs, one entry with ``num_logs`` 0.
- ``LOG_REQUEST_DATA`` (id, ofs, count) -> ``LOG_DATA`` (id, ofs, count, data[90]) from ``ofs`` on, 90 bytes each,
  until ``count`` bytes or the end of the file, paced (:data:`PACKETS_PER_TURN` each turn of the plant's loop, at
  most every :data:`TURN_S`) so that a ground station's socket is not flooded; a request reaching past the end
  ends with a short packet, or one of count 0 when the file ends on a whole packet (MAVProxy's end of file). A new
  request replaces the one in progress (a ground station re-requesting what it missed).
- ``LOG_REQUEST_END`` -> the transfer stops. ``LOG_ERASE`` -> every log but the one being written is deleted.

The log being written is flushed before it is listed or read, so a ground station gets it as it is then.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from mavframe.dialect import mavlink as mav
from sitl_plant.links import Address, Link

DATA_LEN = 90  # LOG_DATA.data
PACKETS_PER_TURN = 16
TURN_S = 0.005  # 16 packets per 5 ms: ~290 kB/s, which MAVProxy's Python parser keeps up with
ALL = 0xFFFF  # LOG_REQUEST_LIST.end: to the last log
LOG_REQUESTS = frozenset({"LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE"})


@dataclass
class Transfer:
    link: Link
    addr: Address
    log_id: int
    fd: int
    ofs: int
    end: int  # the requested range's end, maybe past the file's
    size: int


class LogSource(Protocol):
    """The vehicle's logs (sitl_plant.flight_log): oldest first, the one being written pushed to disk on ``flush``
    and named by ``active`` (it is not erased)."""

    def files(self) -> list[tuple[str, Path]]: ...
    def flush(self) -> None: ...
    def active(self) -> Path | None: ...


class LogServer:
    def __init__(self, ids: tuple[int, int], source: LogSource) -> None:
        self.ids = ids
        self.source = source
        self.transfer: Transfer | None = None
        self._next_turn = 0.0

    @property
    def busy(self) -> bool:
        return self.transfer is not None

    def handle(self, m: Any, link: Link, addr: Address) -> None:
        if m.target_system != self.ids[0] or m.target_component not in (0, self.ids[1]):
            return
        t = m.get_type()
        if t == "LOG_REQUEST_LIST":
            self._list(m.start, m.end, link, addr)
        elif t == "LOG_REQUEST_DATA":
            self._start(m.id, m.ofs, m.count, link, addr)
        elif t == "LOG_REQUEST_END":
            self._stop()
        elif t == "LOG_ERASE":
            self._stop()
            keep = self.source.active()
            for _, p in self.source.files():
                if p != keep:
                    with contextlib.suppress(OSError):
                        p.unlink()

    def _files(self) -> list[Path]:
        self.source.flush()
        return [p for _, p in self.source.files() if p.is_file()]

    def _list(self, start: int, end: int, link: Link, addr: Address) -> None:
        files = self._files()
        n = len(files)
        if n == 0:
            link.send(mav.MAVLink_log_entry_message(0, 0, 0, 0, 0), addr)
            return
        last = n - 1 if end == ALL else min(end, n - 1)
        for i in range(max(0, start), last + 1):
            st = files[i].stat()
            link.send(mav.MAVLink_log_entry_message(i, n, n - 1, int(st.st_mtime), st.st_size), addr)

    def _start(self, log_id: int, ofs: int, count: int, link: Link, addr: Address) -> None:
        self._stop()
        files = self._files()
        if not 0 <= log_id < len(files):
            return
        try:
            fd = os.open(files[log_id], os.O_RDONLY)
        except OSError:
            return
        size = os.fstat(fd).st_size
        self.transfer = Transfer(link, addr, log_id, fd, ofs, ofs + count, size)
        self._next_turn = 0.0
        self.poll(time.monotonic())

    def _stop(self) -> None:
        if self.transfer is not None:
            os.close(self.transfer.fd)
            self.transfer = None

    def poll(self, now: float) -> None:
        """Send the next packets of the transfer in progress, if its turn has come."""
        tr = self.transfer
        if tr is None or now < self._next_turn:
            return
        self._next_turn = now + TURN_S
        for _ in range(PACKETS_PER_TURN):
            stop = min(tr.end, tr.size)
            n = max(0, min(DATA_LEN, stop - tr.ofs))
            data = os.pread(tr.fd, n, tr.ofs) if n else b""
            n = len(data)
            if n == 0 and not (tr.end > tr.size and tr.ofs >= tr.size):
                self._stop()  # the requested range is sent
                return
            tr.link.send(mav.MAVLink_log_data_message(tr.log_id, tr.ofs, n, data + bytes(DATA_LEN - n)), tr.addr)
            tr.ofs += n
            if n < DATA_LEN:  # the end of the file: a short packet (or one of count 0) tells the ground
                self._stop()
                return

    def wake_at(self) -> float | None:
        return self._next_turn if self.transfer is not None else None

    def close(self) -> None:
        self._stop()
