"""The vehicle's ULog (sitl_plant/flight_log.py) read back with pyulog, PX4's own reader: one file per arming in the
log directory, the info tags, the parameters and their changes, the logged strings, PX4's topics at PX4's
intervals, the ground truth equal to the record, a clean cut on SIGTERM and a readable file after SIGKILL."""

from __future__ import annotations

import csv
import math
import signal
import struct
from pathlib import Path

import numpy as np
import pytest
from plant_flight import arm_and_start, fly, hover_items, upload
from plant_harness import mavlink
from pyulog import ULog

from pyulog_tools import pyulog_tools_say_nothing_wrong
from quadrotor.airframe import load_airframe
from sitl_plant.params import PARAM_DEFS
from support.small_disk import small_disk

pytestmark = pytest.mark.processes
M = mavlink
FLIGHT_REVIEW_TOPICS = ("vehicle_local_position", "vehicle_global_position", "vehicle_attitude",
                        "vehicle_angular_velocity", "vehicle_attitude_setpoint", "vehicle_local_position_setpoint",
                        "trajectory_setpoint", "actuator_motors", "actuator_outputs", "vehicle_status",
                        "vehicle_land_detected", "failure_detector_status", "vehicle_local_position_groundtruth",
                        "vehicle_attitude_groundtruth", "sim_fault", "sim_wind")


def read_rows(path: Path) -> list[dict[str, float]]:
    with open(path) as f:
        r = csv.DictReader(f)
        return [{k: float(v) for k, v in row.items()} for row in r]


def message_boundaries_reach_the_end(path: Path) -> int:
    """Walk the file by ULog's message headers: the file ends exactly where a whole message ends. Returns how many
    data messages it holds."""
    data = path.read_bytes()
    assert data[:7] == b"ULog\x01\x12\x35"
    i, n, count = 16, len(data), 0
    while i < n:
        size, kind = struct.unpack_from("<HB", data, i)
        assert i + 3 + size <= n, f"a cut message at byte {i} of {n}"
        count += kind == ord("D")
        i += 3 + size
    return count


def test_one_ulog_per_flight_with_params_texts_topics_and_truth(start_plant, tmp_path):
    rec = tmp_path / "rec.csv"
    p = start_plant("--record", str(rec))  # the log directory by default: ./log, as PX4 SITL's
    g, c = p.gcs, p.comp
    assert upload(g, hover_items(z=2.0, hold_s=5.0)) == M.MAV_MISSION_ACCEPTED
    assert not (tmp_path / "log").exists()  # nothing before arming (SDLOG_MODE 0)
    arm_and_start(g)
    n = 750  # 3 s of mission time
    fly(c, n // 2, z_ref=2.0)
    g.send(M.MAVLink_param_set_message(1, 1, b"SIM_FAULT_T", 20.0, M.MAV_PARAM_TYPE_REAL32))
    assert g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "SIM_FAULT_T").param_value == 20.0
    fly(c, n - n // 2, z_ref=2.0)
    assert g.command(400, 0, 21196).result == M.MAV_RESULT_ACCEPTED  # forced: the log ends at the disarm
    g.expect_text("disarm: forced in the air")
    g.expect_text("crash:", timeout=10.0)
    assert p.stop() == 0
    logs = sorted((tmp_path / "log").glob("*/*.ulg"))
    assert len(logs) == 1, logs
    day, name = logs[0].parent.name, logs[0].name
    assert len(day) == 10 and day[4] == day[7] == "-" and name.endswith(".ulg") and name[2] == name[5] == "_"
    info = pyulog_tools_say_nothing_wrong(logs[0], tmp_path / "csv")
    assert "sys_name: quadftc" in info

    u = ULog(str(logs[0]))
    assert u.msg_info_dict["sys_name"] == "quadftc" and u.msg_info_dict["ver_hw"] == "SITL"
    assert len(u.msg_info_dict["ver_sw"]) in (5, 40) and u.msg_info_dict["sys_uuid"] == f"{0x5141444654430001:016x}"
    assert u.msg_info_dict["time_ref_utc"] == 0 and u.msg_info_dict["ver_data_format"] == 1
    # every parameter, at its value when armed; the change later, in order
    assert u.initial_parameters["SIM_FAULT_T"] == 10.0 and u.initial_parameters["COM_OBL_ACT"] == 0
    assert isinstance(u.initial_parameters["COM_OBL_ACT"], int)
    assert set(u.initial_parameters) == {d.name for d in PARAM_DEFS}
    assert [(name, v) for _t, name, v in u.changed_parameters if name == "SIM_FAULT_T"] == [("SIM_FAULT_T", 20.0)]
    # what the vehicle said, with its severity (ULog levels are the syslog ones, as MAV_SEVERITY)
    said = [(m.log_level, m.message) for m in u.logged_messages]
    forced = [lv for lv, text in said if text.startswith("disarm: forced in the air")]
    assert forced == [ord("0") + M.MAV_SEVERITY_CRITICAL]
    names = {d.name for d in u.data_list}
    assert set(FLIGHT_REVIEW_TOPICS) <= names
    topic = {d.name: d.data for d in u.data_list}
    # PX4's intervals at a 4 ms period: 20 ms -> every 5th period, 100 ms -> every 25th
    gt = topic["vehicle_local_position_groundtruth"]
    assert set(np.diff(gt["timestamp"]).tolist()) == {20000}
    assert set(np.diff(topic["vehicle_local_position"]["timestamp"]).tolist()) == {100000}
    # 50 ms is 12.5 periods: 12 and 13 in turn, 50 ms on average, as PX4's SubscriptionInterval keeps the rate
    att = np.diff(topic["vehicle_attitude"]["timestamp"])
    assert set(att.tolist()) == {48000, 52000} and abs(att.mean() - 50000) <= 4000 / len(att)
    # the truth equals the record: each ground-truth sample is the state the record holds at that mission time,
    # in NED as float32 (the telemetry's encoding)
    rows = {int(r["t_us"]): r for r in read_rows(rec)}
    fault = topic["sim_fault"]
    t0 = int(fault["timestamp"][0] - fault["timestamp_mission"][0])  # boot time of mission time 0
    assert t0 > 0 and np.all(fault["timestamp"] - fault["timestamp_mission"] == t0)
    checked = 0
    for i, ts in enumerate(gt["timestamp"].tolist()):
        r = rows[ts - t0]
        f32 = np.float32
        assert (gt["x"][i], gt["y"][i], gt["z"][i]) == (f32(r["y"]), f32(r["x"]), f32(-r["z"]))
        assert (gt["vx"][i], gt["vy"][i], gt["vz"][i]) == (f32(r["dy"]), f32(r["dx"]), f32(-r["dz"]))
        checked += 1
    assert checked == n // 5 + 1  # states 0 .. n (the one after the last answer too)
    assert abs(gt["z"][-1] + 2.0) < 0.3  # hovering near 2 m up (NED z = -2) when disarmed
    # vehicle_status: armed in AUTO.MISSION (PX4's NAVIGATION_STATE_AUTO_MISSION 3), disarmed at the end
    st = topic["vehicle_status"]
    assert st["arming_state"][0] == 2 and 3 in st["nav_state"].tolist() and st["arming_state"][-1] == 1
    # the motors as PX4 logs them: the thrust applied over the period just flown, normalised; unused channels NaN
    motors = topic["actuator_motors"]
    w2max = load_airframe("paper").w2_max
    for i, ts in enumerate(motors["timestamp"].tolist()):
        flown = rows.get(ts - t0 - 4000)
        for m in range(4):
            assert motors[f"control[{m}]"][i] == np.float32(0.0 if flown is None else flown[f"w2_{m + 1}"] / w2max)
    assert motors["control[0]"][-1] > 0.4 and np.all(np.isnan(motors["control[4]"]))
    # the timed mission's set-point: the hover point, 2 m up (NED z = -2)
    sp = topic["vehicle_local_position_setpoint"]
    assert np.all(sp["z"] == np.float32(-2.0)) and np.all(np.abs(sp["x"]) < 1e-6)  # 1e-7 degree items


def test_ulog_path_no_log_and_sigterm_cut(start_plant, tmp_path):
    one = tmp_path / "one.ulg"
    p = start_plant("--ulog", str(one))
    g, c = p.gcs, p.comp
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    fly(c, 400)
    assert p.stop(signal.SIGTERM) == 0  # in flight: the log is cut where the flight is, whole
    assert not (tmp_path / "log").exists()
    data_messages = message_boundaries_reach_the_end(one)
    u = ULog(str(one))
    gt = next(d.data for d in u.data_list if d.name == "vehicle_local_position_groundtruth")
    assert data_messages > 0 and len(gt["timestamp"]) >= 400 // 5 - 1
    q = start_plant("--no-log")
    assert upload(q.gcs, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(q.gcs)
    fly(q.comp, 50)
    assert q.stop() == 0
    assert not (tmp_path / "log").exists()


def test_sigkill_leaves_a_log_readable_to_its_last_whole_message(start_plant, tmp_path):
    p = start_plant()
    g, c = p.gcs, p.comp
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    fly(c, 800)  # 3.2 s: flushed at each second of flight
    p.proc.send_signal(signal.SIGKILL)
    p.proc.wait(10)
    (log,) = (tmp_path / "log").glob("*/*.ulg")
    assert message_boundaries_reach_the_end(log) > 0
    pyulog_tools_say_nothing_wrong(log, tmp_path / "csv")
    u = ULog(str(log))
    gt = next(d.data for d in u.data_list if d.name == "vehicle_local_position_groundtruth")
    assert (gt["timestamp"][-1] - gt["timestamp"][0]) >= 2_000_000  # at least two seconds on disk
    assert not math.isnan(float(gt["z"][-1]))


def test_a_full_disk_costs_the_ulog_not_the_flight(start_plant, tmp_path):
    with small_disk(tmp_path / "disk", 48) as disk:
        ulg = disk / "f.ulg"
        p = start_plant("--ulog", str(ulg))
        g, c = p.gcs, p.comp
        assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
        arm_and_start(g)
        seen = fly(c, 1500)  # 6 s: about 110 KiB of ULog for a 48 KiB disk
        assert [s.hsq.time_usec for s in seen] == [k * 4000 for k in range(1500)]  # not one period lost
        _, text = g.expect_text("storage: ulog f.ulg", 5.0)
        assert "ENOSPC" in text and "flight goes on" in text
        assert p.stop() == 0 and "Traceback" not in p.log()
        assert message_boundaries_reach_the_end(ulg) > 0  # cut back to its whole messages
        gt = next(d.data for d in ULog(str(ulg)).data_list if d.name == "vehicle_local_position_groundtruth")
        assert 0 < len(gt["timestamp"]) < 1500 // 5
