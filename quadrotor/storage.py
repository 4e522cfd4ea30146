"""What a record does when its disk fails it (ENOSPC, EIO): degrade, never end the flight.

A write that raises ``OSError`` abandons the file: it is closed (what the buffer still held is lost), a CSV is cut
back to its last complete line (truncating needs no free space), and the record says it is incomplete from then
on; the daemon warns the ground once (``STATUSTEXT``, an MQTT event) and flies on. Nothing is retried: a disk that
failed once is not trusted with the rest of the flight, and a retry per period would be a stall per period.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

_TAIL = 1 << 16  # a row is far shorter: the last newline is in the last 64 KiB


def describe(exc: OSError) -> str:
    name = errno.errorcode.get(exc.errno or 0, "")
    return f"{name} {exc.strerror}".strip() if exc.strerror else (name or type(exc).__name__)


def cut_to_last_line(path: Path) -> None:
    """Drop a partly written last line (a row cut by the failed write)."""
    with contextlib.suppress(OSError), open(path, "rb+") as f:
        size = f.seek(0, os.SEEK_END)
        start = max(0, size - _TAIL)
        f.seek(start)
        tail = f.read()
        nl = tail.rfind(b"\n")
        f.truncate(start + nl + 1 if nl >= 0 else start)


def abandon(f: IO[Any] | None, path: Path, lines: bool) -> None:
    """Close a file whose write failed (the close's own flush fails too: ignored) and, for a CSV, cut it back to
    whole lines."""
    if f is not None:
        with contextlib.suppress(OSError, ValueError):
            f.close()
    if lines:
        cut_to_last_line(path)


class RowFile:
    """A CSV record with that policy, the one writer of the plant's and the companion's records: ``start`` opens the
    file (truncated, the header first) at each new mission, ``write`` appends whole rows, and the first write the
    disk fails abandons the file cut back to whole rows, tells ``on_failure`` why (once) and drops every later
    write until the next ``start``, which tries the disk again. ``buffering`` is ``open``'s: what the caller's row
    rate wants."""

    def __init__(self, path: str | Path, header: str, on_failure: Callable[[str], None] | None = None,
                 buffering: int = -1) -> None:
        self.path = Path(path)
        self.header = header
        self.on_failure = on_failure
        self.buffering = buffering
        self.failure: str | None = None
        self._f: IO[str] | None = None

    @property
    def is_open(self) -> bool:
        return self._f is not None

    def open(self) -> None:
        """Open the file (truncated, the header written and flushed); OSError if the disk refuses: at a daemon's
        start that is the caller's error to report, not a failure in flight."""
        self.failure = None
        self._f = open(self.path, "w", newline="", buffering=self.buffering)  # noqa: SIM115 - until close()
        self._header()

    def start(self) -> bool:
        """The file anew at a new mission: truncated, the header written and flushed; False (and ``on_failure``)
        if the disk fails it."""
        self.failure = None
        try:
            if self._f is None:
                self.open()
            else:
                self._f.seek(0)
                self._f.truncate()
                self._header()
        except OSError as exc:
            self._fail(exc)
            return False
        return True

    def _header(self) -> None:
        assert self._f is not None
        self._f.write(self.header + "\n")
        self._f.flush()

    def write(self, rows: str) -> bool:
        """Append ``rows`` (whole lines, each ending in a newline); False if the file is abandoned or not open."""
        if self._f is None:
            return False
        try:
            self._f.write(rows)
        except OSError as exc:
            self._fail(exc)
            return False
        return True

    def flush(self) -> None:
        if self._f is not None:
            try:
                self._f.flush()
            except OSError as exc:
                self._fail(exc)

    def close(self) -> None:
        if self._f is not None:
            try:
                self._f.close()
            except OSError as exc:
                self._fail(exc)
            self._f = None

    def _fail(self, exc: OSError) -> None:
        abandon(self._f, self.path, lines=True)
        self._f = None
        self.failure = describe(exc)
        if self.on_failure is not None:
            self.on_failure(self.failure)
