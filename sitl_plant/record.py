"""The full-rate truth record of a mission: one CSV row per control period.

Row k holds the state at the start of period k (the state sent to the companion, t_us = k * period), the command
received for it (squared speeds, paper units, after clamping) and the applied squared speeds and caps after the
period. Floats are written with ``%.17g`` (17 significant digits), so they read back bit-exactly. Each
``MISSION_START`` starts a new file (truncates); the file is flushed at disarm, crash, SIGINT/SIGTERM.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from quadrotor.storage import RowFile

STATE_NAMES = ("phi", "dphi", "theta", "dtheta", "psi", "dpsi", "x", "dx", "y", "dy", "z", "dz")
_ROW = "%d," + ",".join(["%.17g"] * 24) + "\n"  # one format string: twice as fast as joining reprs
HEADER = ",".join(("t_us", *STATE_NAMES, *(f"w2_cmd_{i}" for i in range(1, 5)), *(f"w2_{i}" for i in range(1, 5)),
                   *(f"w2_cap_{i}" for i in range(1, 5))))


class Record:
    """``on_failure(record, error)`` is called once when the disk fails a write (quadrotor.storage.RowFile, the
    writer the companion's record shares): the record is then cut to its last whole row, ``failure`` says why, and
    the rest of the mission is not recorded."""

    def __init__(self, path: str | Path, on_failure: Callable[[Record, str], None] | None = None) -> None:
        self.path = Path(path)
        self._file = RowFile(self.path, HEADER, self._failed, buffering=1 << 16)
        self.rows = 0
        self._ended = False
        self._t_us: int | None = None  # the row being written, for failed_at_us
        self.on_failure = on_failure
        self.failed_at_us: int | None = None

    @property
    def failure(self) -> str | None:
        return self._file.failure

    def start(self) -> None:
        self.failed_at_us = None  # a new mission tries the disk again
        self.rows = 0
        self._ended = False
        self._t_us = 0
        self._file.start()

    def row(self, t_us: int, x: list[float], w2_cmd: list[float], w2: np.ndarray, cap: np.ndarray) -> None:
        self._t_us = t_us
        if self._file.write(_ROW % (t_us, *x, *w2_cmd, *w2.tolist(), *cap.tolist())):
            self.rows += 1

    def end(self, t_us: int, x: list[float]) -> None:
        """The last row: the state at the end of the last period flown (a crash inside it shows only here),
        with the command columns empty (nan). Written once per mission."""
        if not self._file.is_open or self._ended or self.rows == 0:
            return
        self._t_us = t_us
        if self._file.write(f"{t_us},{','.join(map(repr, x))}{',nan' * 12}\n"):
            self._ended = True

    def flush(self) -> None:
        self._t_us = None
        self._file.flush()

    def close(self) -> None:
        self._t_us = None
        self._file.close()

    def _failed(self, error: str) -> None:
        self.failed_at_us = self._t_us
        if self.on_failure is not None:
            self.on_failure(self, error)
