"""``quadftc simulate --ulog`` and ``quadftc export --ulog``: the flight's rows as the vehicle's topics, read back
with pyulog (PX4's reader): the truth topic equals flight.csv, the set-points are the companion's, the fault acts from
its onset."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from pyulog import ULog

from pyulog_tools import pyulog_tools_say_nothing_wrong
from quadftc.cli import main as quadftc
from quadftc.lab.flight_data import FlightData
from quadrotor.airframe import load_airframe
from quadrotor.frames import euler_enu_to_ned, quaternion_from_euler

W2MAX = load_airframe("paper").w2_max


def topics(path):
    return {d.name: d.data for d in ULog(str(path)).data_list}


@pytest.mark.processes  # runs pyulog's command-line tools
def test_simulate_ulog_holds_the_flight_csv(tmp_path):
    out, ulg = tmp_path / "sim", tmp_path / "sim.ulg"
    code = quadftc(["simulate", "--duration", "12", "--gamma", "0.3", "--fault-time", "10", "--no-plots",
                    "--out", str(out), "--ulog", str(ulg)])
    assert code == 0
    pyulog_tools_say_nothing_wrong(ulg, tmp_path / "csv")
    data = FlightData.load_csv(out / "flight.csv")
    t = topics(ulg)
    k_of = {int(round(tk * 1e6)): k for k, tk in enumerate(data.t)}
    gt = t["vehicle_local_position_groundtruth"]
    assert len(gt["timestamp"]) == 12000 // 20 + 1  # every 20 ms of 12 s, both ends
    f32 = np.float32
    for i, ts in enumerate(gt["timestamp"].tolist()):
        x = data.x[k_of[ts]]
        assert (gt["x"][i], gt["y"][i], gt["z"][i]) == (f32(x[8]), f32(x[6]), f32(-x[10]))
        assert (gt["vx"][i], gt["vy"][i], gt["vz"][i]) == (f32(x[9]), f32(x[7]), f32(-x[11]))
    att = t["vehicle_attitude_groundtruth"]
    for i in (0, 100, len(att["timestamp"]) - 1):
        x = data.x[k_of[int(att["timestamp"][i])]]
        q = quaternion_from_euler(*euler_enu_to_ned(x[0], x[2], x[4]))
        assert [att[f"q[{j}]"][i] for j in range(4)] == [f32(v) for v in q]
    # the companion's attitude set-point and reference, in NED
    sp = t["vehicle_attitude_setpoint"]
    for i in (1, 50, 200):
        k = k_of[int(sp["timestamp"][i])]
        r, p, y = euler_enu_to_ned(data.att_ref[k, 0], data.att_ref[k, 1], data.ref[k, 9])
        assert (sp["roll_body"][i], sp["pitch_body"][i], sp["yaw_body"][i]) == (f32(r), f32(p), f32(y))
    lsp = t["vehicle_local_position_setpoint"]
    k = k_of[int(lsp["timestamp"][30])]
    assert (lsp["x"][30], lsp["y"][30], lsp["z"][30]) == (f32(data.ref[k, 1]), f32(data.ref[k, 0]),
                                                         f32(-data.ref[k, 2]))
    # motor 1 hard-over gamma 0.3 from t = 10 s: flagged from then on, its cap lowered, as the record has it
    fd, fault = t["failure_detector_status"], t["sim_fault"]
    onset = fd["timestamp"] >= 10_000_000
    assert np.all(fd["fd_motor"] == onset) and np.all(fd["motor_failure_mask"] == np.where(onset, 1, 0))
    assert fault["gamma"][0] == f32(0.3) and fault["motor"][0] == 1 and fault["kind"][0] == 0
    late = fault["timestamp"] > 10_100_000
    assert np.all(fault["w2_cap[0]"][late] == f32(0.7)) and np.all(fault["w2_cap[1]"] == 1.0)
    # the wind is not in flight.csv: unknown, not zero
    assert np.all(np.isnan(t["sim_wind"]["velocity[0]"]))
    motors = t["actuator_motors"]
    k = k_of[int(motors["timestamp"][40])]
    assert motors["control[2]"][40] == f32(data.w2[k - 1, 2] / W2MAX)


def test_export_of_a_simulated_flight_equals_simulate_ulog(tmp_path):
    out, ulg = tmp_path / "sim", tmp_path / "sim.ulg"
    assert quadftc(["simulate", "--duration", "3", "--no-plots", "--out", str(out), "--ulog", str(ulg)]) == 0
    assert quadftc(["export", str(out), "--ulog"]) == 0
    exported = out / "export.ulg"
    a, b = topics(ulg), topics(exported)
    assert set(a) == set(b)
    for name in a:
        assert set(a[name]) == set(b[name])
        for field, col in a[name].items():
            np.testing.assert_array_equal(col, b[name][field], err_msg=f"{name}.{field}")
    # not a flight directory, or nothing asked: exit 2 with one line
    assert quadftc(["export", str(out)]) == 2
    shutil.rmtree(out / "x", ignore_errors=True)
    (out / "x").mkdir()
    assert quadftc(["export", str(out / "x"), "--ulog"]) == 2
    assert json.loads((out / "summary.json").read_text())["completed"] is True
