"""The plant when its companion goes quiet in flight: the loss failsafe (land, terminate) and hold, which keeps
the last command."""

from __future__ import annotations

import numpy as np
import pytest
from plant_flight import (
    ARMED,
    altitude_control,
    arm_and_start,
    fly,
    hover_items,
    upload,
)
from plant_record import AUTO_LAND, AUTO_MISSION, W2MAX, M, force_disarm, read_record

from quadrotor.airframe import load_airframe

pytestmark = pytest.mark.processes


@pytest.mark.parametrize("action", ["land", "terminate"])
def test_companion_loss_failsafe(start_plant, tmp_path, action):
    rec = tmp_path / "rec.csv"
    p = start_plant("--record", str(rec), "--loss-timeout", "0.5", "--loss-action", action)
    g, c = p.gcs, p.comp
    assert upload(g, hover_items(z=1.0)) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    fly(c, 750, z_ref=1.0)  # 3 s: airborne at ~1 m; then the companion goes quiet
    # when the plant declares the loss is its wall clock's business (a busy machine delays it): the 3 s bound only
    # keeps the test finite; that it waits out --loss-timeout first is what the plant's deadline tests check
    sev, text = g.expect_text("failsafe: companion lost", timeout=3.0)
    assert sev == M.MAV_SEVERITY_CRITICAL
    assert text.endswith(f"action: {action}")
    ss = g.expect("SYS_STATUS")
    ctl = M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    assert ss.onboard_control_sensors_present & ctl == ctl and not ss.onboard_control_sensors_health & ctl
    if action == "land":
        hb = g.expect("HEARTBEAT", cond=lambda m: m.custom_mode == AUTO_LAND)
        assert hb.system_status == M.MAV_STATE_CRITICAL and hb.base_mode & ARMED
        g.expect_text("failsafe: touched down", timeout=10.0)
    else:
        hb = g.expect("HEARTBEAT", cond=lambda m: m.system_status == M.MAV_STATE_FLIGHT_TERMINATION)
        assert not hb.base_mode & ARMED
        sev, _ = g.expect_text("crash: ground impact", timeout=10.0)
        assert sev == M.MAV_SEVERITY_EMERGENCY
    g.expect("HEARTBEAT", cond=lambda m: not m.base_mode & ARMED)
    rows = read_record(rec)
    assert [r["t_us"] for r in rows] == [k * 4000 for k in range(len(rows))]
    after = rows[750:]
    assert after, "the plant kept stepping on its own after the loss"
    expect_w2 = 0.9 * load_airframe("paper").hover_w2 if action == "land" else 0.0
    assert all(r["w2_cmd_1"] == expect_w2 and r["w2_cmd_4"] == expect_w2 for r in after[1:])
    assert rows[-1]["z"] < 0.05


def test_companion_loss_hold_keeps_last_command(start_plant, tmp_path):
    rec = tmp_path / "rec.csv"
    p = start_plant("--record", str(rec), "--loss-timeout", "0.5", "--loss-action", "hold")
    g, c = p.gcs, p.comp
    assert upload(g, hover_items(z=1.0)) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    seen = fly(c, 500, z_ref=1.0)
    _, text = g.expect_text("failsafe: companion lost", timeout=3.0)
    assert text.endswith("action: hold last command")
    g.drain()
    hb = g.expect("HEARTBEAT")
    assert hb.base_mode & ARMED and hb.custom_mode == AUTO_MISSION and hb.system_status == M.MAV_STATE_CRITICAL
    last = seen[-1]
    u = float(np.float32(altitude_control(-last.lpn.z, -last.lpn.vz, 1.0))) * W2MAX
    # the plant flies on by itself at wall pace: wait until it has stepped past the loss, then stop it
    t0 = g.flight_t0_ms()
    g.expect("LOCAL_POSITION_NED", timeout=5.0, cond=lambda m: m.time_boot_ms - t0 > 500 * 4 + 400)
    t_off = force_disarm(g)
    rows = read_record(rec)
    assert len(rows) > 600
    assert all(r["w2_cmd_1"] == u and r["w2_cmd_3"] == u for r in rows[500:] if r["t_us"] < t_off)
