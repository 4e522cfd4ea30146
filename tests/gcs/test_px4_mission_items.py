"""PX4 mission items against their semantics (docs/missions.md), uploaded with pymavlink as QGroundControl writes a
plan (takeoff, a speed change, ROI, a camera item twice, a waypoint with a hold, a loiter, a jump, a delay, land),
flown by the real plant and companion; and the short benchmark of random stock flows (zero crashes)."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import pytest
from gcs_stack import start_stack

from support.processes import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
from bench_stock_flows import Ground, run

pytestmark = pytest.mark.processes
NAN = math.nan


def test_qgc_style_plan_flies_each_item_as_px4(tmp_path: Path) -> None:
    s = start_stack(tmp_path)
    try:
        s.wait_log("companion", "companion on", 120.0)
        g = Ground(s)
        g.pump(1.0)
        plan = [
            (22, 3, 0.0, 0.0, 0.0, 0.0, 4.0),  # 0 NAV_TAKEOFF to 4 m
            (178, 2, 1.0, 3.0, 0.0, 0.0, NAN),  # 1 DO_CHANGE_SPEED 3 m/s
            (195, 3, 0.0, 0.0, 30.0, 30.0, 0.0),  # 2 DO_SET_ROI_LOCATION
            (2000, 2, 0.0, 0.0, 0.0, 0.0, NAN),  # 3 IMAGE_START_CAPTURE: skipped
            (16, 3, 1.5, 0.0, 10.0, 0.0, 6.0),  # 4 NAV_WAYPOINT, hold 1.5 s
            (2000, 2, 0.0, 0.0, 0.0, 0.0, NAN),  # 5 the camera again: said once only
            (19, 3, 2.0, 0.0, 10.0, 10.0, 6.0),  # 6 NAV_LOITER_TIME 2 s
            (177, 2, 4.0, 1.0, 0.0, 0.0, NAN),  # 7 DO_JUMP to 4, once
            (93, 2, 1.0, -1.0, 0.0, 0.0, NAN),  # 8 NAV_DELAY 1 s
            (21, 3, 0.0, 0.0, 0.0, 10.0, 0.0),  # 9 NAV_LAND 10 m north
        ]
        reached: list[int] = []
        g.upload(plan)
        g.conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        g.conn.mav.command_long_send(1, 1, 176, 0, 1, 4, 4, 0, 0, 0, 0)  # Mission mode: arming started, so it flies
        end_wall = 300.0
        t0 = time.monotonic()
        armed_seen = False
        while time.monotonic() - t0 < end_wall:
            m = g.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            t = m.get_type()
            if t == "MISSION_ITEM_REACHED":
                reached.append(m.seq)
            elif t == "STATUSTEXT":
                g.texts.append(m.text)
                assert not m.text.startswith("crash:"), g.texts
            elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
                armed = bool(m.base_mode & 128)
                armed_seen |= armed
                if armed_seen and not armed:
                    break
        assert armed_seen and "mission: 10 items accepted" in g.texts
        dedup = [k for i, k in enumerate(reached) if i == 0 or reached[i - 1] != k]
        assert dedup == [0, 4, 6, 4, 6, 9], reached  # the jump flew 4 and 6 again, once
        skipped = [t for t in g.texts if "skipped" in t]  # the first 50-character chunk of each STATUSTEXT
        assert skipped == ["mission: IMAGE_START_CAPTURE (2000) skipped, this "]
        assert any(t.startswith("landed at t=") for t in g.texts) and any(t.startswith("landed: disarmed")
                                                                          for t in g.texts)
    finally:
        s.close()
    log = s.log("plant")
    assert "crash:" not in log and "failsafe" not in log
    assert log.count("mission: IMAGE_START_CAPTURE (2000) skipped, this vehicle has no camera") == 1


def test_random_stock_flows_never_crash() -> None:
    """A small count of bench_stock_flows' sequences (the benchmark flies >= 200)."""
    tally = run(sequences=2, seed=21, steps=4)
    assert tally.sequences == 2 and tally.commands > 0
    assert tally.crashes == [] and tally.not_landed == []


def test_a_second_mission_start_to_the_squares_ground_point_lands(tmp_path: Path) -> None:
    """Issue 21: MISSION_START 0 in the air flew back to the square's first point, on the ground, and ended in
    EMERGENCY. The leg to an item on the ground is a landing now: across, then down at MPC_LAND_SPEED."""
    s = start_stack(tmp_path)
    try:
        s.wait_log("companion", "companion on", 120.0)
        g = Ground(s)
        g.pump(1.0)
        square = [(16, 6, 3.0, 0.0, 0.0, 0.0, 0.0), (16, 6, 3.0, 0.0, 1.5, 0.0, 2.0),
                  (16, 6, 3.0, 0.0, 1.5, 1.5, 2.0), (16, 6, 0.0, 0.0, 0.0, 1.5, 2.0)]
        g.upload(square)
        g.command(400, 1)
        g.command(300, 0, 0)
        g.wait_vehicle(7.0)  # on the leg to item 2, 2 m up
        g.command(300, 0, 0)
        g.wait_vehicle(120.0, until_disarmed=True)
    finally:
        s.close()
    assert not [t for t in g.texts if t.startswith(("crash", "failsafe"))], g.texts
    assert any(t.startswith("landed at t=") for t in g.texts) and not g.armed
