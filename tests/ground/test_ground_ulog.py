"""``quadftc fly`` leaves the vehicle's ULog in the flight directory (flight.ulg), and ``quadftc export`` turns the
directory (flight.csv, the tlog's texts and parameters) into a ULog: both read by pyulog, both with the truth of the
records."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from pyulog import ULog

from pyulog_tools import pyulog_tools_say_nothing_wrong
from quadftc.lab.flight_data import FlightData

pytestmark = pytest.mark.processes


def test_fly_writes_flight_ulg_and_export_converts_the_directory(tracker, tmp_path):
    out = tmp_path / "fly"
    r = tracker.quadftc(["fly", "--duration", "4", "--gamma", "0.2", "--fault-time", "2", "--out", str(out),
                         "--no-plots", "--mcap"], out)
    assert r.code == 0, r.stderr
    ulg = out / "flight.ulg"
    pyulog_tools_say_nothing_wrong(ulg, tmp_path / "csv")
    u = ULog(str(ulg))
    assert u.initial_parameters["SIM_FAULT_GAMMA"] == pytest.approx(0.2) and u.initial_parameters["SIM_FAULT_MOT"] == 1
    said = [m.message for m in u.logged_messages]
    assert any(s.startswith("fault: motor 1 hard-over gamma 0.2 active at t=2.000") for s in said), said
    data = FlightData.load_csv(out / "flight.csv")
    k_of = {int(round(t * 1e6)): k for k, t in enumerate(data.t)}
    gt = next(d.data for d in u.data_list if d.name == "vehicle_local_position_groundtruth")
    fault = next(d.data for d in u.data_list if d.name == "sim_fault")
    t0 = int(fault["timestamp"][0] - fault["timestamp_mission"][0])
    f32 = np.float32
    checked = 0
    for i, ts in enumerate(gt["timestamp"].tolist()):
        k = k_of.get(ts - t0)
        if k is None:
            continue  # past the directory's rows (the vehicle logs until it is disarmed)
        x = data.x[k]
        assert (gt["x"][i], gt["y"][i], gt["z"][i]) == (f32(x[8]), f32(x[6]), f32(-x[10]))
        checked += 1
    assert checked >= 4000 // 20
    # export: the same directory as a ULog, its times lined up with the vehicle's (FLIGHT_T0 from the tlog)
    assert tracker.quadftc(["export", str(out), "--ulog"], out).code == 0
    pyulog_tools_say_nothing_wrong(out / "export.ulg", tmp_path / "csv2")
    e = ULog(str(out / "export.ulg"))
    egt = next(d.data for d in e.data_list if d.name == "vehicle_local_position_groundtruth")
    common = np.intersect1d(egt["timestamp"], gt["timestamp"])
    assert len(common) >= 4000 // 20
    for f in ("x", "y", "z", "vx", "vy", "vz"):
        a = egt[f][np.isin(egt["timestamp"], common)]
        b = gt[f][np.isin(gt["timestamp"], common)]
        np.testing.assert_array_equal(a, b, err_msg=f)
    assert e.initial_parameters["SIM_FAULT_GAMMA"] == pytest.approx(0.2)
    assert any(m.message.startswith("fault: motor 1 hard-over") for m in e.logged_messages)
    # --mcap: flight.mcap beside it, on the same clock (FLIGHT_T0 from the tlog): mcap's reader opens it
    with open(out / "flight.mcap", "rb") as f:
        tf = [(m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(topics=["/tf"])]
    assert len(tf) == len(data.t) and tf[0][0] == 1000 * t0

