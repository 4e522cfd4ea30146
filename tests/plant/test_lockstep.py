"""Lockstep flights through a real plant process with an in-test companion: the record and the frames, stale
and duplicate answers and resends, a second mission start, NAV_LAND, run-to-run bit identity, HOME_POSITION."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from plant_flight import (
    ARMED,
    HOVER_FRACTION,
    altitude_control,
    answer,
    arm_and_start,
    fly,
    fly_targets,
    hover_items,
    next_state,
    upload,
)
from plant_record import AUTO_LAND, AUTO_MISSION, W2MAX, M, force_disarm, read_record, state_of

from quadrotor.airframe import load_airframe
from quadrotor.geodetic import Home
from quadrotor.mission import items_from_points
from quadrotor.wire import encode_hil, encode_standard

pytestmark = pytest.mark.processes


def test_hover_flight_record_and_frames(start_plant, tmp_path):
    rec = tmp_path / "rec.csv"
    p = start_plant("--record", str(rec))
    g, c = p.gcs, p.comp
    assert upload(g, hover_items(z=2.0, hold_s=5.0)) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    n = 1500  # 6 s of mission time: item 1 (t = 5 s) is reached, item 2 (t = 10 s) is not
    seen = fly(c, n, z_ref=2.0)
    assert [s.hsq.time_usec for s in seen] == [k * 4000 for k in range(n)]
    hb = g.expect("HEARTBEAT")
    assert hb.custom_mode == AUTO_MISSION and hb.base_mode & ARMED and hb.system_status == M.MAV_STATE_ACTIVE
    # the plan cannot change under a running mission
    g.send(M.MAVLink_mission_count_message(1, 1, 1, 0))
    assert g.expect("MISSION_ACK").type == M.MAV_MISSION_DENIED
    assert g.command(400, 0, 21196).result == M.MAV_RESULT_ACCEPTED
    # motors off in the air: the vehicle falls under the model's physics until it hits the ground
    assert g.expect_text("disarm: forced in the air")[0] == M.MAV_SEVERITY_CRITICAL
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED  # falling: in the air
    assert g.expect_text("arm: refused")[1] == "arm: refused in the air"
    _, text = g.expect_text("crash: ground impact", timeout=10.0)
    all_rows = read_record(rec)
    rows, fall = all_rows[:n], all_rows[n:]
    assert [r["t_us"] for r in all_rows] == [k * 4000 for k in range(len(all_rows))]
    assert fall and all(r[f"w2_cmd_{i}"] == 0.0 for r in fall for i in range(1, 5))
    h0, v0 = fall[0]["z"], fall[0]["dz"]
    grav = load_airframe("paper").g
    t_fall = (v0 + math.sqrt(v0 * v0 + 2.0 * grav * h0)) / grav  # h0 + v0 t - g t^2 / 2 = 0
    t_hit = float(text.split("at t=")[1])
    assert abs(t_hit - (fall[0]["t_us"] * 1e-6 + t_fall)) <= 0.012, (t_hit, t_fall)  # 3 periods
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED  # crashed
    home = Home()
    for k in (0, 1, 300, 777, n - 1):
        x = state_of(rows[k])
        s, h = encode_standard(x), encode_hil(x, home)
        st = seen[k]
        assert (st.lpn.x, st.lpn.y, st.lpn.z, st.lpn.vz) == (s["x"], s["y"], s["z"], s["vz"])
        assert (st.att.roll, st.att.pitch, st.att.yaw) == (s["roll"], s["pitch"], s["yaw"])
        assert (st.hsq.lat, st.hsq.lon, st.hsq.alt, st.hsq.vz) == (h.lat, h.lon, h.alt, h.vz)
        u = altitude_control(-st.lpn.z, -st.lpn.vz, 2.0)
        w2 = float(np.float32(u)) * W2MAX  # the command went over the wire as float32
        assert [rows[k][f"w2_cmd_{i}"] for i in range(1, 5)] == [w2] * 4
        assert [rows[k][f"w2_{i}"] for i in range(1, 5)] == [w2] * 4
        assert [rows[k][f"w2_cap_{i}"] for i in range(1, 5)] == [W2MAX] * 4
    z = np.array([r["z"] for r in rows])
    assert z[0] == 0.0 and z.max() > 1.8 and abs(z[-1] - 2.0) < 0.05  # lifted off and hovers at 2 m
    # GCS stream, stamped with the boot clock, which ran before the start and runs on with simulated time:
    # mission time = time_boot_ms - FLIGHT_T0 exactly, so LOCAL_POSITION_NED.z = -z and relative_alt = 1000 z of
    # the record's row at that mission time. Never back, over the whole session (MAVProxy checks it).
    t0 = g.flight_t0_ms()
    stamped = [m for m in g.received if hasattr(m, "time_boot_ms") and m.get_srcComponent() == 1]
    assert t0 > 0 and [m.time_boot_ms for m in stamped] == sorted(m.time_boot_ms for m in stamped)
    assert any(m.time_boot_ms < t0 for m in stamped) and max(m.time_boot_ms for m in stamped) >= t0 + 4 * n
    checked = 0
    for m in g.find(("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")):
        ms = m.time_boot_ms - t0
        k = ms // 4
        if ms % 4 or not 0 < k < n:
            continue
        zk = rows[k]["z"]
        if m.get_type() == "LOCAL_POSITION_NED":
            assert m.z == float(np.float32(-zk))
        else:
            assert m.relative_alt == round(1000.0 * zk)
            assert m.alt == encode_hil(state_of(rows[k]), home).alt
        checked += 1
    assert checked > 100
    final = [m for m in g.find("GLOBAL_POSITION_INT") if 5500 < m.time_boot_ms - t0 < 4 * n]
    assert final and all(abs(m.relative_alt - 2000) <= 50 for m in final)
    assert all(abs(m.z + 2.0) <= 0.05 for m in g.find("LOCAL_POSITION_NED") if 5500 < m.time_boot_ms - t0 < 4 * n)
    # mission progress is the plant's: items reached when mission time passes t_i
    assert [m.seq for m in g.find("MISSION_ITEM_REACHED")] == [0, 1]
    assert g.find("MISSION_CURRENT")[-1].seq == 1
    # ATTITUDE on the GCS link at 20 Hz of simulated time: ~120 in 6 s
    assert 100 <= len([m for m in g.find("ATTITUDE") if 0 < m.time_boot_ms - t0 <= 6000]) <= 125


def test_duplicate_stale_unarmed_answers_and_resend(start_plant, tmp_path):
    rec = tmp_path / "rec.csv"
    p = start_plant("--record", str(rec), "--resend-timeout", "40")
    g, c = p.gcs, p.comp
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    st = next_state(c)
    assert st.hsq.time_usec == 0
    u = HOVER_FRACTION * 1.1
    answer(c, 0, u)
    answer(c, 0, u)  # duplicate: must not advance time twice
    answer(c, 123, u)  # stale
    st = next_state(c)
    while st.hsq.time_usec == 0:  # resends of state 0 that crossed our answer
        st = next_state(c)
    assert st.hsq.time_usec == 4000
    # no answer for 4000 yet: the plant resends the same state (every 40 ms) and does not move on
    t0 = time.monotonic()
    times = []
    while time.monotonic() - t0 < 0.4:
        m = c.recv(0.1)
        if m is not None and m.get_type() == "HIL_STATE_QUATERNION":
            times.append(m.time_usec)
    assert times and set(times) == {4000}
    assert 5 <= len(times) <= 12
    answer(c, 4000, u, mode=0)  # the companion does not fly yet: ignored
    c.drain()
    assert next_state(c).hsq.time_usec == 4000
    answer(c, 4000, u)
    st = next_state(c)
    while st.hsq.time_usec == 4000:  # a resend may have been in flight
        st = next_state(c)
    assert st.hsq.time_usec == 8000
    force_disarm(g)
    rows = read_record(rec)
    assert [r["t_us"] for r in rows] == [0, 4000]
    assert rows[1]["w2_cmd_1"] == float(np.float32(u)) * W2MAX
    assert p.stop() == 0
    assert "2 answers" in p.log() and "2 stale" in p.log() and "1 unarmed" in p.log()


def test_second_mission_start_is_a_new_leg_not_a_restart(start_plant):
    """Issue 17 finding 4: a MISSION_START while the mission runs does not restart mission time (the vehicle dived
    from 2.0 to 0.65 m when the reference jumped back to t = 0); NaN is refused, a start from an item is a leg to
    it from where the vehicle is, at MPC_XY_CRUISE. The flight is started the other PX4 way: Mission mode on the
    ground, then arm."""
    p = start_plant()
    g, c = p.gcs, p.comp
    items = items_from_points([(0.0, 0.0, 0.0, 2.0), (5.0, 3.0, 0.0, 2.0), (10.0, 3.0, 0.0, 2.0)], Home())
    assert upload(g, items) == M.MAV_MISSION_ACCEPTED
    # PX4: Mission mode selected on the ground, then arming starts the mission (mission time 0)
    assert g.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4).result == M.MAV_RESULT_ACCEPTED
    assert g.command(400, 1).result == M.MAV_RESULT_ACCEPTED
    seen = fly(c, 500)
    assert [s.hsq.time_usec for s in seen] == [k * 4000 for k in range(500)]
    # a MISSION_START for item 0 then (a ground station's next step) changes nothing: no leg, time runs on
    assert g.command(300, 0, 0).result == M.MAV_RESULT_ACCEPTED
    same = fly_targets(c, 20)
    assert [st.hsq.time_usec for st, _ in same] == [k * 4000 for k in range(500, 520)]
    assert all(t is None for _, t in same)
    last = same[-1][0]
    assert g.command(300, math.nan, 0).result == M.MAV_RESULT_DENIED
    assert "must be a whole number" in g.expect_text("mission start: first item")[1]
    assert g.command(300, 1, 0).result == M.MAV_RESULT_ACCEPTED
    legs = fly_targets(c, 50)
    times = [st.hsq.time_usec for st, _ in legs]
    assert times[0] > last.hsq.time_usec and times == sorted(times)  # mission time runs on
    legs = legs[1:] if legs[0][1] is None else legs  # the state sent before the command came has none
    tgt = [t for _, t in legs if t is not None]
    assert len(tgt) == len(legs)  # each state has its set-point: the leg to item 1
    # the leg starts where the vehicle was and as it moved (continuous: the trajectory generator starts from the
    # vehicle's state at the command; the first set-point is one period on), towards item 1 (3 m east): the
    # horizontal speed builds up at MPC_JERK_AUTO (4 m/s^3) from rest, v = j dt^2 k (k + 1) / 2 after k periods
    # (acceleration j dt k, well below MPC_ACC_HOR and below what the distance to stop in allows), due east
    first, st0 = tgt[0], legs[0][0]
    assert math.dist((first.x, first.y, first.z), (st0.lpn.x, st0.lpn.y, st0.lpn.z)) < 0.01
    jdt2 = 4.0 * 0.004 * 0.004
    for n in range(len(tgt)):
        assert tgt[n].vy == pytest.approx(jdt2 * (n + 1) * (n + 2) / 2, rel=1e-4), n
        assert abs(tgt[n].vx) < 1e-6  # north: what the vehicle's own drift was at the command
    assert g.expect("HEARTBEAT").custom_mode == AUTO_MISSION


def test_nav_land_command_lands_closed_loop_and_disarms(start_plant, tmp_path):
    """NAV_LAND in flight: AUTO.LAND, the set-point descends from where the vehicle is at MPC_LAND_SPEED (0.7 m/s),
    the companion flies it; at touchdown the motors stop and COM_DISARM_LAND (2 s) later the vehicle disarms."""
    p = start_plant()
    g, c = p.gcs, p.comp
    assert upload(g, hover_items(z=1.0)) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    fly(c, 500, z_ref=1.0)
    assert g.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    hb = g.expect("HEARTBEAT", cond=lambda m: m.custom_mode == AUTO_LAND)
    assert hb.system_status == M.MAV_STATE_ACTIVE  # commanded, not a failsafe
    def landed(_st: object) -> bool:
        g.poll()
        return any(t.startswith("landed at t=") for _, t in g.texts())

    legs = fly_targets(c, 3000, stop=landed)
    tgt = [(st.hsq.time_usec, t) for st, t in legs if t is not None]
    # the descent starts from the vehicle's state (here still climbing into its hover) and goes over to
    # MPC_LAND_SPEED along the jerk-limited profile (MPC_JERK_AUTO 4 m/s^3, MPC_ACC_UP/DOWN_MAX 3-4 m/s^2: 0.88 m/s
    # of change takes about a second, 250 periods), then holds it exactly until touchdown
    st0, first = next((st, t) for st, t in legs if t is not None)
    assert math.dist((first.x, first.y, first.z), (st0.lpn.x, st0.lpn.y, st0.lpn.z)) < 0.01
    # the vehicle's vertical speed at the command, a period before this state (its own acceleration, ~6 m/s^2)
    assert first.vz == pytest.approx(st0.lpn.vz, abs=0.03)
    vz = np.array([t.vz for _, t in tgt])
    at_speed = int(np.argmax(np.abs(vz - 0.7) < 1e-4))
    assert 150 < at_speed < 350 and np.abs(vz[at_speed:] - 0.7).max() < 1e-4 and len(vz) > at_speed + 60
    assert vz.max() <= 0.7 * (1 + 1e-3) and np.all(np.diff(vz[:at_speed]) > 0)
    acc = np.diff(vz) / 0.004
    assert acc.max() <= 3.0 * (1 + 1e-3) and np.abs(np.diff(acc)).max() / 0.004 < 4.1
    (t0, a), (t1, b) = tgt[at_speed], tgt[at_speed + 50]
    assert (b.z - a.z) / ((t1 - t0) * 1e-6) == pytest.approx(0.7, rel=1e-3)  # NED z grows: down at 0.7 m/s
    _, landed_text = g.expect_text("landed at t=", timeout=10.0)
    def disarmed_seen(_st: object) -> bool:
        g.poll()
        return any(t.startswith("landed: disarmed") for _, t in g.texts())

    fly_targets(c, 520, stop=disarmed_seen)  # ~2 s more: the motors are off, whatever the companion says
    _, disarmed = g.expect_text("landed: disarmed", timeout=10.0)
    t_land = float(landed_text.split("at t=")[1].split(",")[0])
    t_disarm = float(disarmed.split("at t=")[1].split(" ")[0])
    assert t_disarm - t_land == pytest.approx(2.0, abs=0.0045)  # COM_DISARM_LAND, to one period
    g.expect("HEARTBEAT", cond=lambda m: not m.base_mode & ARMED)
    assert g.expect("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert not [t for _, t in g.texts() if t.startswith(("failsafe", "crash"))]


def test_lockstep_is_bit_identical_run_to_run(start_plant, tmp_path):
    texts = []
    for i in range(2):
        rec = tmp_path / f"rec{i}.csv"
        p = start_plant("--record", str(rec), "--fault-motor", "1", "--gamma", "0.2", "--fault-time", "1.0")
        assert upload(p.gcs, hover_items()) == M.MAV_MISSION_ACCEPTED
        arm_and_start(p.gcs)
        fly(p.comp, 500)
        assert force_disarm(p.gcs) == 500 * 4000  # then the fall, under the model's physics alone
        texts.append(rec.read_text())
        assert p.stop() == 0
    assert texts[0] == texts[1]
    assert len(read_record(tmp_path / "rec0.csv")) > 500


def test_home_position_on_request(start_plant):
    p = start_plant("--home", "47.5,8.25,500")
    g = p.gcs
    assert g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == M.MAV_RESULT_ACCEPTED
    hp = g.expect("HOME_POSITION")
    assert (hp.latitude, hp.longitude, hp.altitude) == (475_000_000, 82_500_000, 500_000)
    assert (hp.x, hp.y, hp.z) == (0.0, 0.0, 0.0)
    gp = g.expect("GLOBAL_POSITION_INT")  # on the ground at home: the same point
    assert (gp.lat, gp.lon, gp.alt, gp.relative_alt) == (475_000_000, 82_500_000, 500_000, 0)
    # DO_SET_HOME, as MAVSDK's set_home and MAVProxy send it: HOME_POSITION at once (before the ACK), then the vehicle
    # (still at the origin) is 3 m below home; a degree of latitude is 111 181 m there (WGS-84's meridian radius of
    # curvature at 47.5 degrees, a (1 - e^2) / (1 - e^2 sin^2 lat)^1.5, times pi / 180)
    g.drain()
    assert g.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 47.5001, 8.25, 503.0).result == M.MAV_RESULT_ACCEPTED
    hp = [m for m in g.received if m.get_type() in ("HOME_POSITION", "COMMAND_ACK")][-2]
    lat32 = round(float(np.float32(47.5001)) * 1e7)  # COMMAND_LONG's params are float32: 9 cm off
    assert hp.get_type() == "HOME_POSITION" and (hp.latitude, hp.longitude) == (lat32, 82_500_000)
    north = (lat32 - 475_000_000) * 1e-7 * 111_181.0
    assert abs(hp.altitude - 503_000) <= 1 and abs(hp.x - north) < 0.005 and abs(hp.y) < 1e-6
    assert abs(hp.z + 3.0) < 1e-3
    gp = g.expect("GLOBAL_POSITION_INT")
    assert (gp.lat, gp.alt, gp.relative_alt) == (475_000_000, 500_000, -3000)
    # COMMAND_INT, as MAVSDK 4.1's set_home sends it: GLOBAL_RELATIVE_ALT frame, z AMSL (PX4 reads z as AMSL)
    g.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_DO_SET_HOME, 0, 0, 0,
                                         math.nan, math.nan, math.nan, 475_000_000, 82_500_000, 502.0))
    assert g.expect("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_DO_SET_HOME).result == M.MAV_RESULT_ACCEPTED
    assert g.expect("GLOBAL_POSITION_INT").relative_alt == -2000
    assert g.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 47.5, 8.25, math.nan).result == M.MAV_RESULT_DENIED
    assert g.command(M.MAV_CMD_DO_SET_HOME, 1).result == M.MAV_RESULT_ACCEPTED  # param1 1: here
    hp = g.expect("HOME_POSITION")
    assert (hp.latitude, hp.longitude, hp.altitude, hp.x, hp.y, hp.z) == (475_000_000, 82_500_000, 500_000, 0, 0, 0)
    assert g.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 48.5, 8.25, 500.0).result == M.MAV_RESULT_DENIED  # 111 km
    assert g.expect_text("home: refused")[1].startswith("home: refused, 48.5, 8.25, 500.0 is not within 10 km")
