"""What changes the vehicle in flight: a fault and wind set at run time, PX4's failure injection, NaN commands
clamped and then the crash."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from plant_flight import (
    answer,
    arm_and_start,
    fly,
    hover_items,
    next_state,
    upload,
)
from plant_record import W2MAX, M, force_disarm, read_record

from quadrotor.airframe import load_airframe
from quadrotor.protocol import VehicleEvent

pytestmark = pytest.mark.processes


def test_fault_set_at_run_time_caps_motor_from_onset(start_plant, tmp_path):
    rec = tmp_path / "rec.csv"
    p = start_plant("--record", str(rec))
    g, c = p.gcs, p.comp
    for name, v in (("SIM_FAULT_T", 0.5), ("SIM_FAULT_GAMMA", 0.3), ("SIM_FAULT_MOT", 1.0)):
        g.send(M.MAVLink_param_set_message(1, 1, name.encode(), v, M.MAV_PARAM_TYPE_REAL32))
        g.expect("PARAM_VALUE", cond=lambda m, n=name: m.param_id == n)
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    fly(c, 250)
    sev, text = g.expect_text("fault:")
    assert sev == M.MAV_SEVERITY_CRITICAL
    assert text == "fault: motor 1 hard-over gamma 0.3 active at t=0.500"
    g.drain()
    assert g.expect("HEARTBEAT").system_status == M.MAV_STATE_CRITICAL
    force_disarm(g)
    rows = read_record(rec)
    cap = (1.0 - float(np.float32(0.3))) * W2MAX
    # period k's last physics substep is at 4k + 3 ms: the cap acts from the period starting at 500 ms
    assert all(r["w2_cap_1"] == W2MAX for r in rows if r["t_us"] < 500_000)
    assert all(r["w2_cap_1"] == cap for r in rows if r["t_us"] >= 500_000)
    assert all(r["w2_cap_2"] == W2MAX for r in rows)
    assert all(r["w2_1"] <= cap for r in rows if r["t_us"] >= 500_000)


def test_nan_commands_clamped_once_then_crash(start_plant, tmp_path):
    p = start_plant("--fault-motor", "2", "--gamma", "0.2", "--fault-time", "100")
    g, c = p.gcs, p.comp
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    fly(c, 400)
    for _ in range(1000):  # motors off: ~1.5 s of mission time to fall from 2 m
        st = next_state(c, timeout=1.0)
        answer(c, st.hsq.time_usec, [math.nan, -math.inf, -1.0, 0.0])
        g.poll()
        if VehicleEvent.CRASH in g.events():
            break
    assert VehicleEvent.CRASH in g.events()
    sev, crash = g.expect_text("crash:")  # the words, for humans
    assert sev == M.MAV_SEVERITY_EMERGENCY and "ground impact" in crash
    clamped = [t for _, t in g.texts() if t.startswith("actuators: clamped")]
    assert len(clamped) == 1 and "clamped 3" in clamped[0]
    g.drain()
    assert g.expect("HEARTBEAT").system_status == M.MAV_STATE_EMERGENCY
    assert not [t for _, t in g.texts() if t.startswith("fault:")]  # onset at 100 s never came
    c.drain()
    later = [m.time_usec for m in c.collect(0.5) if m.get_type() == "HIL_STATE_QUATERNION"]
    assert later and max(later) <= crash_time_us(crash)  # stepping stopped at the crash
    assert g.command(400, 1).result == M.MAV_RESULT_DENIED


def crash_time_us(text: str) -> int:
    return round(float(text.split("t=")[1]) * 1e6)


def test_wind_set_at_run_time_pushes_the_vehicle_downwind(start_plant, tmp_path):
    """SIM_WIND_SPD / SIM_WIND_DIR by the parameter protocol, before and during a mission: the air-relative drag of
    the model pushes a vehicle that holds level towards where the wind blows."""
    rec = tmp_path / "rec.csv"
    p = start_plant("--record", str(rec))
    g, c = p.gcs, p.comp
    for name, v in (("SIM_WIND_SPD", 40.0), ("SIM_WIND_DIR", 270.0)):  # a west wind: the air moves east
        g.send(M.MAVLink_param_set_message(1, 1, name.encode(), v, M.MAV_PARAM_TYPE_REAL32))
        assert g.expect("PARAM_VALUE", cond=lambda m, n=name: m.param_id == n).param_value == v
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    fly(c, 500)
    g.send(M.MAVLink_param_set_message(1, 1, b"SIM_WIND_DIR", 180.0, M.MAV_PARAM_TYPE_REAL32))  # now from the south
    g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "SIM_WIND_DIR")
    fly(c, 500)
    t_off = force_disarm(g)
    rows = [r for r in read_record(rec) if r["t_us"] < t_off]  # the flight, not the fall after the disarm
    af = load_airframe("paper")
    # all four motors alike, no tilt: the drag k_x / m (40 - x') is the only horizontal force, at most 40 k / m
    first = [r for r in rows if r["t_us"] < 2_000_000]
    assert 0.0 < first[-1]["dx"] < 40.0 * af.kx / af.m * 2.0
    assert all(abs(r["dy"]) < 1e-9 for r in first)  # cos(270 deg) is -1.8e-16 in floating point, not 0
    later = rows[-1]
    assert later["dy"] > 0.0 and later["dx"] < 40.0 * af.kx / af.m * 4.0


def test_inject_failure_the_px4_way(start_plant, tmp_path):
    """MAV_CMD_INJECT_FAILURE (420) as MAVSDK's failure.inject sends it: denied until SYS_FAILURE_EN = 1 (PX4's
    default 0); then SYSTEM_MOTOR (101) OFF on motor 2 is the fault model's hard-over gamma 1 from now, announced as
    every fault is; OK clears it; STUCK holds the motor at the speed it turned at the command; instance 0 is every
    motor (OFF: every cap 0), except STUCK (one level for four speeds)."""
    rec = tmp_path / "rec.csv"
    p = start_plant("--record", str(rec))
    g, c = p.gcs, p.comp
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    fly(c, 250)
    off, stuck, ok = M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK, M.FAILURE_TYPE_OK
    assert g.command(M.MAV_CMD_INJECT_FAILURE, 101, off, 2).result == M.MAV_RESULT_DENIED
    assert g.expect_text("failure injection")[1] == "failure injection: refused, SYS_FAILURE_EN is 0"
    one = struct.unpack("<f", struct.pack("<i", 1))[0]  # INT32, byte-wise in the float field (as PX4 and QGC)
    g.send(M.MAVLink_param_set_message(1, 1, b"SYS_FAILURE_EN", one, M.MAV_PARAM_TYPE_INT32))
    g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "SYS_FAILURE_EN")
    assert g.command(M.MAV_CMD_INJECT_FAILURE, 101, stuck, 0).result == M.MAV_RESULT_DENIED  # 4 speeds, 1 level
    assert g.expect_text("failure injection: all")[1].startswith("failure injection: all motors refused, STUCK")
    assert g.command(M.MAV_CMD_INJECT_FAILURE, 101, off, 2).result == M.MAV_RESULT_ACCEPTED
    fly(c, 5)
    sev, text = g.expect_text("fault: motor 2")
    assert sev == M.MAV_SEVERITY_CRITICAL and text.startswith("fault: motor 2 hard-over gamma 1 active at t=")
    t_off = round(float(text.split("at t=")[1]) * 1e6)
    assert g.command(M.MAV_CMD_INJECT_FAILURE, 101, ok, 2).result == M.MAV_RESULT_ACCEPTED
    fly(c, 5)
    assert g.expect_text("fault: cleared")
    assert g.command(M.MAV_CMD_INJECT_FAILURE, 101, stuck, 3).result == M.MAV_RESULT_ACCEPTED
    fly(c, 50, z_ref=3.0)  # the others climb; motor 3 keeps its speed
    assert g.command(M.MAV_CMD_INJECT_FAILURE, 101, ok, 3).result == M.MAV_RESULT_ACCEPTED
    fly(c, 2)
    g.drain()
    t_end = round(float([t for _, t in g.texts() if t.startswith("fault: cleared")][-1].split("at t=")[1]) * 1e6)
    assert g.command(M.MAV_CMD_INJECT_FAILURE, 101, off, 0).result == M.MAV_RESULT_ACCEPTED  # instance 0: all four
    fly(c, 5)
    t_all = round(float(g.expect_text("fault: motor all hard-over gamma 1 active")[1].split("at t=")[1]) * 1e6)
    assert g.command(M.MAV_CMD_INJECT_FAILURE, 101, ok, 0).result == M.MAV_RESULT_ACCEPTED
    fly(c, 2)
    g.drain()
    t_all_end = round(float([t for _, t in g.texts() if t.startswith("fault: cleared")][-1].split("at t=")[1]) * 1e6)
    force_disarm(g)
    every = read_record(rec)
    all_dead = [r for r in every if t_all <= r["t_us"] < t_all_end]
    assert len(all_dead) >= 4 and all(r[f"w2_cap_{i}"] == 0.0 for r in all_dead for i in range(1, 5))
    assert all(r[f"w2_cap_{i}"] > 0.0 for r in every if t_end <= r["t_us"] < t_all for i in range(1, 5))
    rows = [r for r in every if r["t_us"] < t_end]
    dead = [r for r in rows if r["t_us"] >= t_off][:5]
    assert dead and all(r["w2_cap_2"] == 0.0 and r["w2_2"] == 0.0 for r in dead)  # gamma 1: the cap is 0
    assert rows[-1]["w2_3"] != rows[-1]["w2_1"]
    held = {r["w2_3"] for r in rows[-40:]}
    assert len(held) == 1  # stuck: one speed whatever it is told
