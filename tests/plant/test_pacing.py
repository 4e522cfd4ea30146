"""The plant's pace: real time by the wall clock, and lockstep slowed by the speed factor."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from plant_flight import (
    HOVER_FRACTION,
    answer,
    arm_and_start,
    fly,
    hover_items,
    upload,
)
from plant_record import M

pytestmark = pytest.mark.processes


def test_realtime_paced_by_wall_clock(start_plant):
    p = start_plant("--realtime", "--loss-timeout", "0.5")
    g, c = p.gcs, p.comp
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    t0 = time.monotonic()  # before the arming, so before the first state
    arm_and_start(g)
    stamps = []
    while time.monotonic() - t0 < 1.0:
        m = c.recv(0.2)
        if m is not None and m.get_type() == "HIL_STATE_QUATERNION":
            stamps.append(m.time_usec)
            answer(c, m.time_usec, HOVER_FRACTION * 1.05)
    wall = time.monotonic() - t0
    assert len(stamps) >= 2 and all(s % 4000 == 0 for s in stamps) and stamps == sorted(stamps)
    # paced by the wall clock: the vehicle's time never runs ahead of it (lockstep at speed factor 0 would fly
    # ~30 s in this second); how far it falls behind on a busy machine is not the plant's to promise
    assert (stamps[-1] - stamps[0]) * 1e-6 <= wall + 0.004
    _, text = g.expect_text("failsafe: companion lost", timeout=3.0)
    assert text.endswith("action: land")


def test_speed_factor_paces_lockstep(start_plant, tmp_path):
    """--speed-factor 1 (PX4 SITL's): lockstep at real-time pace, the same numbers; a bad factor is one line, exit 2."""
    rec = tmp_path / "rec.csv"
    p = start_plant("--speed-factor", "1", "--record", str(rec))
    g, c = p.gcs, p.comp
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    t0 = time.monotonic()
    seen = fly(c, 250)
    wall = time.monotonic() - t0
    assert [s.hsq.time_usec for s in seen] == [k * 4000 for k in range(250)]
    assert wall >= 0.95 * 249 * 0.004, wall  # state k goes out at its slot, k x 4 ms after the start
    r = subprocess.run([sys.executable, "-m", "sitl_plant", "--speed-factor", "-1"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and r.stderr.strip().endswith(
        "speed factor -1.0 is out of range; allowed 0 (as fast as possible) or [0.01, 1000]")
