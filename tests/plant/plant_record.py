"""The plant tests' shared reading of a flight: the plant's record read back row by row, the state of a row, the
forced disarm that ends a flight in the air (the record is complete once the vehicle is down), PX4 custom modes."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from plant_harness import mavlink

from quadrotor.airframe import load_airframe
from sitl_plant.record import HEADER

M = mavlink
W2MAX = load_airframe("paper").w2_max
AUTO_MISSION = (4 << 16) | (4 << 24)  # PX4 custom mode: main mode AUTO, sub mode MISSION
AUTO_LAND = (4 << 16) | (6 << 24)  # AUTO, LAND


def read_record(path: Path) -> list[dict[str, float]]:
    with open(path) as f:
        r = csv.reader(f)
        header = next(r)
        assert ",".join(header) == HEADER
        rows = [{k: (int(v) if k == "t_us" else float(v)) for k, v in zip(header, row, strict=True)} for row in r]
    # A closing row (the state after the last period, no command) may follow the periods; it is not a period.
    if rows and math.isnan(rows[-1]["w2_cmd_1"]):
        end = rows.pop()
        assert not rows or end["t_us"] == rows[-1]["t_us"] + 4000
    assert not any(math.isnan(r["w2_cmd_1"]) for r in rows)
    return rows


def state_of(row: dict[str, float]) -> np.ndarray:
    return np.array([row[k] for k in ("phi", "dphi", "theta", "dtheta", "psi", "dpsi", "x", "dx", "y", "dy", "z",
                                      "dz")])


def force_disarm(g) -> int | None:
    """Disarm with the force magic; in the air the motors stop and the vehicle falls: wait until it hits the ground
    (the record is complete then) and return the mission time of the disarm, us (None: it was on the ground)."""
    g.drain()
    assert g.command(400, 0, 21196).result == M.MAV_RESULT_ACCEPTED
    forced = [t for _, t in g.texts() if t.startswith("disarm: forced in the air")]
    if not forced:
        try:
            forced = [g.expect_text("disarm: forced in the air", timeout=0.5)[1]]
        except AssertionError:
            return None
    g.expect_text("crash:", timeout=10.0)  # the fall ends on the ground (or tumbling, if it was tilting)
    return round(float(forced[0].split("at t=")[1].split(",")[0]) * 1e6)
