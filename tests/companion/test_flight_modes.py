"""PX4 flight modes through the real processes (sitl_plant + companion, lockstep), driven with pymavlink's own
helpers (``mavfile.set_mode`` -> MAV_CMD_DO_SET_MODE with px4_map's numbers, ``mode_string_v10`` to read the
heartbeat back) and plain COMMAND_LONGs as MAVSDK sends them (NAV_TAKEOFF with NaN params, NAV_LAND)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from companion_gcs import Gcs
from companion_stack import Processes, start_flight, wait_log
from flight_records import read_plant_record
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from quadrotor.airframe import load_airframe
from quadrotor.protocol import VehicleEvent

TAKEOFF_ALT = 2.5  # MIS_TAKEOFF_ALT default
PERIOD_S = 0.004


def vehicle_heartbeat(gcs: Gcs, cond, timeout: float = 20.0):
    return gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and cond(m), timeout,
                        "a vehicle heartbeat")


def mode_name(m) -> str:
    return mavutil.mode_string_v10(m)


def set_mode(gcs: Gcs, name: str) -> int:
    """pymavlink's own PX4 helper: MAV_CMD_DO_SET_MODE, param1 base mode, param2 main, param3 sub mode of px4_map.
    (``mavfile.set_mode`` picks it from the newest HEARTBEAT of the system, any component: the companion's, routed
    to the ground as PX4 routes it, says MAV_AUTOPILOT_INVALID and sends it down the ArduPilot path. A PX4 with a
    companion computer does the same to pymavlink.)"""
    gcs.conn.set_mode_px4(name, None, None)
    ack = gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_DO_SET_MODE, 5.0,
                       f"the ACK of set_mode({name})")
    return int(ack.result)


def texts_with(gcs: Gcs, prefix: str) -> list[str]:
    return [t for t in gcs.statustexts if t.startswith(prefix)]


def wait_text(gcs: Gcs, prefix: str, timeout: float) -> str:
    if not texts_with(gcs, prefix):
        gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith(prefix), timeout, repr(prefix))
    return texts_with(gcs, prefix)[-1]


def t_of(text: str) -> float:
    return float(text.split("at t=")[1].split(",")[0].split(" ")[0])


def position_at(rows: np.ndarray, header: list[str], t: float) -> np.ndarray:
    k = int(np.argmin(np.abs(rows[:, 0] * 1e-6 - t)))
    return rows[k, [header.index("x"), header.index("y"), header.index("z")]]


def test_mission_hold_rtl_land_with_pymavlink_set_mode(procs: Processes) -> None:
    f = start_flight(procs)
    g = f.gcs
    try:
        assert g.conn.mode_mapping() is mavutil.px4_map  # pymavlink sees a PX4 vehicle (the companion does not count)
        assert mode_name(vehicle_heartbeat(g, lambda m: True)) == "LOITER"  # Hold on the ground
        assert set_mode(g, "RTL") == mavlink.MAV_RESULT_DENIED  # disarmed, on the ground: refused, and why
        assert wait_text(g, "mode RTL: refused", 5.0) == "mode RTL: refused, arm first"
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        # the mission starts by switching to AUTO.MISSION, as MAVSDK's start_mission and QGC do
        assert set_mode(g, "MISSION") == mavlink.MAV_RESULT_ACCEPTED
        hb = vehicle_heartbeat(g, lambda m: mode_name(m) == "MISSION")
        assert hb.custom_mode == (4 << 16) | (4 << 24) and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        f.fly_until(15.0)
        assert set_mode(g, "LOITER") == mavlink.MAV_RESULT_ACCEPTED
        t_hold = t_of(wait_text(g, "mode: LOITER", 5.0))
        f.fly_until(t_hold + 8.0)
        assert mode_name(g.heartbeat) == "LOITER"
        assert set_mode(g, "RTL") == mavlink.MAV_RESULT_ACCEPTED
        t_rtl = t_of(wait_text(g, "mode: RTL", 5.0))
        vehicle_heartbeat(g, lambda m: mode_name(m) == "RTL")
        t_landed = t_of(wait_text(g, "landed at t=", 120.0))
        t_disarmed = t_of(wait_text(g, "landed: disarmed", 30.0))
        vehicle_heartbeat(g, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        wait_log(f.companion, "event disarmed", 10.0)
    finally:
        g.close()
    header, rows, _ = read_plant_record(f.plant_record)
    t = rows[:, 0] * 1e-6
    # Hold: from the switch on, the position stays where it was. The vehicle flew the square's leg at 0.15 m/s;
    # stopping from v with the closed loop's damping takes well under a metre: bound it by the tracking error before
    # the switch (what the law already allows) plus v x 1 s of braking.
    p_hold = position_at(rows, header, t_hold)
    held = rows[(t >= t_hold) & (t < t_rtl)][:, [header.index("x"), header.index("y"), header.index("z")]]
    drift = np.linalg.norm(held - p_hold, axis=1).max()
    assert drift < 0.25, drift
    # RTL ends at home, on the ground, and disarms COM_DISARM_LAND = 2 s after touchdown
    end = rows[-1, [header.index("x"), header.index("y"), header.index("z")]]
    assert math.hypot(end[0], end[1]) < 0.15 and end[2] == 0.0, end
    assert t_disarmed - t_landed == pytest.approx(2.0, abs=PERIOD_S + 1e-9)
    assert not g.saw(VehicleEvent.CRASH, VehicleEvent.FAILSAFE)


def test_takeoff_hold_land_and_auto_disarm(procs: Processes) -> None:
    f = start_flight(procs)
    g = f.gcs
    try:
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        nan = math.nan
        # MAVSDK's action.takeoff(): NAV_TAKEOFF, every param NaN (MIS_TAKEOFF_ALT applies)
        assert g.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan) == mavlink.MAV_RESULT_ACCEPTED
        vehicle_heartbeat(g, lambda m: mode_name(m) == "TAKEOFF")
        # at the takeoff altitude PX4 switches to Hold
        vehicle_heartbeat(g, lambda m: mode_name(m) == "LOITER", timeout=60.0)
        t_top = g.last_time_ms / 1000
        f.fly_until(t_top + 3.0)
        # MAVSDK's action.land(): NAV_LAND, param4 NaN
        assert g.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, 0, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
        vehicle_heartbeat(g, lambda m: mode_name(m) == "LAND")
        t_landed = t_of(wait_text(g, "landed at t=", 60.0))
        t_disarmed = t_of(wait_text(g, "landed: disarmed", 30.0))
        wait_log(f.companion, "event disarmed", 10.0)
    finally:
        g.close()
    header, rows, _ = read_plant_record(f.plant_record)
    z = rows[:, header.index("z")]
    t = rows[:, 0] * 1e-6
    hold = z[(t > t_top + 1.0) & (t < t_top + 3.0)]
    assert hold.size and np.abs(hold - TAKEOFF_ALT).max() < 0.1, (hold.min(), hold.max())
    assert z[-1] == 0.0 and t_disarmed - t_landed == pytest.approx(2.0, abs=PERIOD_S + 1e-9)
    assert not g.saw(VehicleEvent.CRASH)


def test_forced_disarm_in_the_air_falls_as_physics_says(procs: Processes) -> None:
    f = start_flight(procs)
    g = f.gcs
    try:
        g.arm_and_start()
        f.fly_until(15.0)
        # arducopter_disarm-style force: MAV_CMD_COMPONENT_ARM_DISARM param2 21196
        assert g.force_disarm() == mavlink.MAV_RESULT_ACCEPTED
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_DENIED  # falling: refused
        t_off = t_of(wait_text(g, "disarm: forced in the air", 5.0))
        t_hit = t_of(wait_text(g, "crash: ground impact", 10.0))
    finally:
        g.close()
    header, _, at_disarm = read_plant_record(f.plant_record)  # the rows the companion flew, then the fall
    assert at_disarm is not None and at_disarm[0] == round(t_off * 1e6)
    h0, v0 = at_disarm[header.index("z")], at_disarm[header.index("dz")]
    grav = load_airframe("paper").g
    expected = (v0 + math.sqrt(v0 * v0 + 2 * grav * h0)) / grav
    assert t_hit - t_off == pytest.approx(expected, abs=3 * PERIOD_S), (t_hit - t_off, expected, h0)


def test_auto_disarm_without_takeoff(procs: Processes) -> None:
    f = start_flight(procs)
    g = f.gcs
    try:
        g.conn.mav.param_set_send(1, 1, b"COM_DISARM_PRFLT", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
        g.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_DISARM_PRFLT", 5.0, "PARAM_VALUE")
        t0 = time.monotonic()
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        wait_text(g, "disarmed: no takeoff", 5.0)
        waited = time.monotonic() - t0
        vehicle_heartbeat(g, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    finally:
        g.close()
    # COM_DISARM_PRFLT = 1 s of wall time (the vehicle does not step), counted from the arming, which the command
    # sent after t0 caused: never sooner (wait_text's 5 s bounds the wait; a busy machine may make it later)
    assert waited >= 1.0, waited
