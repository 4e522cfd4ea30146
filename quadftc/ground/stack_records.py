"""From the two processes' full-rate records to the flight ``quadftc simulate`` would have recorded.

The plant flies on for a few periods after the ground has seen the end (duration reached, an experiment crash)
and before its disarm arrives, so the merged record is cut where the in-process loop stops:
- duration reached: rows 0..n-1 flown, row n = the state at t = duration (from the plant's row n) as the final
  row, its controller columns empty (NaN), as ``simulate`` writes it;
- an experiment crash at row k (position error, or a tilt limit tighter than the plant's): rows 0..k flown,
  row k+1 final (``simulate`` steps period k before it looks at the verdict);
- a physical crash seen in row j: rows 0..j-1 flown, row j final.
The verdict is the accumulator's (``quadftc.lab.simulate.judge``) over the cut record, the same code as in-process.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadftc.lab.flight_data import STATE_COLUMNS, FlightData
from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import judge
from quadftc.lab.verdict import A_CRASH, A_CRASH_T
from quadrotor.crash import CRASH_POSITION


@dataclass
class StackFlight:
    data: FlightData
    acc: np.ndarray
    notes: list[str] = field(default_factory=list)
    final_row: str = ""  # where the end-of-flight state came from
    rows_recorded: int = 0  # plant record rows (periods the plant flew, plus its end row if it writes one)


def _end_row(data: FlightData, k: int) -> None:
    """Row k becomes an end-of-flight row: the state only, every controller and motor column NaN."""
    for name in ("ref", "u_cmd", "u_sat", "w2_cmd", "w2", "w2_cap", "att_ref"):
        getattr(data, name)[k] = np.nan


def load_stack_flight(scenario: Scenario, plant_csv: Path, companion_csv: Path) -> StackFlight:
    full = FlightData.from_records(plant_csv, companion_csv)
    notes: list[str] = []
    rows = len(full.t)
    n = scenario.n_steps
    if rows == 0:
        raise ValueError(f"{plant_csv}: the plant recorded no period (the mission never stepped)")
    period = scenario.timing.period_us
    expected = np.arange(rows) * period / 1e6
    if not np.array_equal(full.t, expected):
        bad = int(np.argmax(full.t != expected))
        raise ValueError(f"{plant_csv}: row {bad} has t = {full.t[bad]!r} s, expected {expected[bad]!r} s "
                         "(rows must be consecutive periods from mission time 0)")
    plant_end_row = not np.all(np.isfinite(_last_plant_w2_cmd(plant_csv)))
    if rows > n:
        data = full.truncated(n + 1)
        _end_row(data, n)
        final = f"plant record row {n} (the state at t = {n * period / 1e6:g} s)"
    else:
        data = full
        if plant_end_row:
            final = f"the plant's end-of-flight row {rows - 1}"
        else:
            final = "missing"
            notes.append(f"the plant record ends with period {rows - 1} flown and has no end-of-flight row (the "
                         f"state after it): a crash inside the last period cannot be judged from the record")
    flown = np.isfinite(data.w2_cmd[:, 0])
    missing = [k for k in range(len(data.t)) if not flown[k] and k < len(data.t) - 1]
    if missing:
        notes.append(f"the companion record has no row for {len(missing)} flown period(s), first at t = "
                     f"{data.t[missing[0]]:g} s (judged as state-only rows)")
    acc = judge(scenario, data)
    if acc[A_CRASH] != 0.0:
        k = round(acc[A_CRASH_T] * 1e6 / period)
        keep = k + 2 if int(acc[A_CRASH]) == CRASH_POSITION else k + 1
        if keep > len(data.t):
            notes.append(f"the record ends at row {len(data.t) - 1}, before the end row {keep - 1} of the crash")
            keep = len(data.t)
        else:
            final = f"row {keep - 1} of the record (the end of the crash period)"
        data = data.truncated(keep)
        _end_row(data, keep - 1)
    return StackFlight(data, acc, notes, final, rows)


def start_difference(data: FlightData) -> str | None:
    """Why a flight of a vehicle that was already running is not ``simulate``'s for the same words, as far as its
    record shows: simulate starts at rest at the origin, and a vehicle that flew before starts where it landed (the
    mission's points do not move with it). None if the first row is that state exactly."""
    x0 = data.x[0]
    if not np.any(x0 != 0.0):
        return None
    moved = ", ".join(f"{name} {v:.3g}" for name, v in zip(STATE_COLUMNS, x0, strict=True) if v != 0.0)
    return (f"the vehicle started at {moved} (m, rad, and per s), not at rest at the origin where simulate starts "
            "(it had flown before: it starts where it landed), so this flight is not simulate's for the same words; "
            "a plant started afresh flies simulate's flight")


def _last_plant_w2_cmd(plant_csv: Path) -> np.ndarray:
    """The plant's own w2_cmd columns of its last row (NaN in an end-of-flight row)."""
    last = ""
    with open(plant_csv) as f:
        for line in f:
            if line.strip():
                last = line
    return np.array([float(v) for v in last.split(",")[13:17]])
