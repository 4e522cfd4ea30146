"""The companion's full-rate record: one CSV row per controller update, floats written so they read back exactly.

The ground merges it with the plant's record by ``t_us``. Like the plant's record, each mission starts the file
anew (truncated, header first), so the two always describe the same flight. Rows are buffered and written in
blocks, when the mission stops (disarm), at least every 0.25 s of wall time (``daemon.RECORD_FLUSH_S``) and at
shutdown (SIGTERM), so the control loop does not wait on the disk and a reader after the flight gets every row.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from quadlaws.controller import O_PHID, O_REF, O_THETAD, O_UCMD, O_USAT, O_W2
from quadrotor.storage import RowFile

HEADER = ("t_us,x_ref,y_ref,z_ref,vx_ref,vy_ref,vz_ref,ax_ref,ay_ref,az_ref,psi_ref,"
          "F_cmd,tau_phi_cmd,tau_theta_cmd,tau_psi_cmd,F,tau_phi,tau_theta,tau_psi,"
          "w2_cmd_1,w2_cmd_2,w2_cmd_3,w2_cmd_4,phi_d,theta_d")
COLUMNS = tuple(HEADER.split(","))
# Output-vector indices of the columns after t_us, in header order.
OUT_INDEX = np.array([*range(O_REF, O_REF + 10), *range(O_UCMD, O_UCMD + 4), *range(O_USAT, O_USAT + 4),
                      *range(O_W2, O_W2 + 4), O_PHID, O_THETAD])
_BLOCK = 2500


class FlightRecord:
    """Appends rows to ``path`` (the header is written when the file is opened) through the writer the plant's
    record shares (quadrotor.storage.RowFile): a write the disk fails cuts the file to whole rows, calls
    ``on_failure(record, error)`` once and ends the recording until the next mission."""

    def __init__(self, path: str | Path, on_failure: Callable[[FlightRecord, str], None] | None = None) -> None:
        self.path = Path(path)
        self._rows: list[str] = []
        self._file = RowFile(self.path, HEADER, self._failed)
        self.rows_written = 0
        self.on_failure = on_failure

    @property
    def failure(self) -> str | None:
        return self._file.failure

    def __enter__(self) -> FlightRecord:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def restart(self) -> None:
        """A new mission: the file starts again with the header (and a disk that failed is tried again)."""
        self._rows.clear()
        self.rows_written = 0
        if self._file.is_open or self._file.failure is not None:
            self._file.start()

    def add(self, t_us: int, out: np.ndarray) -> None:
        if not self._file.is_open:
            return
        # Formatted now (~10 us) rather than at the flush, so a block write never stalls the loop for long.
        self._rows.append(f"{t_us}," + ",".join(map(repr, out[OUT_INDEX].tolist())))
        if len(self._rows) >= _BLOCK:
            self.flush()

    def flush(self) -> None:
        if self._rows and self._file.write("\n".join(self._rows) + "\n"):
            self.rows_written += len(self._rows)
        self._rows.clear()
        self._file.flush()

    def close(self) -> None:
        self.flush()
        self._file.close()

    def _failed(self, error: str) -> None:
        self._rows.clear()
        if self.on_failure is not None:
            self.on_failure(self, error)


def read_record(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(t_us as int64 (n,), values (n, 24)) from a record written by :class:`FlightRecord`."""
    lines = Path(path).read_text().splitlines()
    if not lines or lines[0] != HEADER:
        raise ValueError(f"{path}: not a companion record (header differs)")
    rows = [ln.split(",") for ln in lines[1:] if ln]
    t = np.array([int(r[0]) for r in rows], dtype=np.int64)
    v = np.array([[float(x) for x in r[1:]] for r in rows]) if rows else np.zeros((0, len(COLUMNS) - 1))
    return t, v
