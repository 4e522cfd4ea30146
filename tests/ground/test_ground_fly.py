"""``quadftc fly`` and ``quadftc compare`` through the real processes, checked against ``quadftc simulate``."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ground_stack import assert_children_gone, children_of, compare_with_simulate

from quadftc.ground.processes import pid_running
from quadftc.lab.flight_data import FlightData
from quadrotor.airframe import load_airframe
from support.ports import free_udp_port

pytestmark = pytest.mark.processes

FAULT = ["--duration", "15", "--reference", "step", "--gamma", "0.3", "--fault-time", "10"]


def test_fly_the_square_equals_simulate(tracker, tmp_path):
    argv = ["--duration", "15"]
    out = tmp_path / "fly"
    r = tracker.quadftc(["fly", *argv, "--out", str(out), "--no-plots"], out)
    assert r.code == 0, r.stderr
    assert r.stdout.startswith("CISMC: COMPLETED the mission (no fault)")
    # progress went to stderr, a line per 5 s of mission time when stderr is not a terminal
    assert "mission started (lockstep)" in r.stderr
    assert [ln for ln in r.stderr.splitlines() if "pos err" in ln][-1].startswith("fly: t= 15.")
    for name in ("plant.tlog", "plant.csv", "companion.csv", "flight.csv", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    kids = assert_children_gone(out)
    assert [k["name"] for k in kids] == ["plant", "companion"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["path"] == "stack" and summary["clock"] == "lockstep"
    assert summary["process_exit_codes"] == {"companion": 0, "plant": 0}  # both stopped by SIGTERM, cleanly
    assert summary["final_row"].startswith("plant record row 3750")
    # the vehicle timed every answer it flew on; lockstep has no wall-clock deadlines to miss
    loop = summary["plant_loop"]
    assert loop["answered"] >= 3750 and loop["missed_deadlines"] == 0 and loop["late_steps"] == 0
    assert 0 < loop["latency_p50_us"] <= loop["latency_p99_us"] <= loop["latency_max_us"] + 1
    assert "loop (lockstep): state -> command latency p50" in r.stdout
    _check_tlog(out / "plant.tlog")
    compare_with_simulate(out, argv)


WORLD = ["--seed", "3", "--wind-speed", "5", "--wind-dir", "30", "--turbulence", "moderate", "--gust-speed", "2",
         "--gust-time", "2", "--motor-tau", "0.03", "--mass-scale", "1.1", "--gamma", "0.2", "--fault-time", "3",
         "--fault-ramp", "1", "--fault", "intermittent:3:gamma=0.02,onset=2,duty=0.4"]


@pytest.mark.parametrize("source, noise", [("standard", "px4-ekf"), ("hil", "mocap")])
def test_fly_in_a_windy_noisy_mismatched_world_equals_simulate(tracker, tmp_path, source, noise):
    """Every part of the world at once (wind, gust, turbulence, state-estimate errors on the state source the
    companion flies on, motor lag, a heavier plant than the controller's model, a ramped fault and an intermittent
    one): the seeded stack flight is simulate's, bit for bit."""
    argv = ["--duration", "6", "--state-source", source, "--state-noise", noise, *WORLD]
    out = tmp_path / "fly"
    r = tracker.quadftc(["fly", *argv, "--out", str(out), "--no-plots"], out)
    assert r.code == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["world"]["seed"] == 3
    assert summary["settings"]["world"]["state_noise"]["name"] == noise
    assert summary["settings"]["mismatch"]["mass_scale"] == 1.1
    assert r.stdout.startswith("CISMC: COMPLETED the mission (motor 1 hard-over gamma=0.2 from t=3 s)")
    compare_with_simulate(out, argv)


def _check_tlog(path: Path) -> None:
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="common")
    seen: dict[str, int] = {}
    for _ in range(200_000):
        m = log.recv_match()
        if m is None:
            break
        seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
    log.close()
    # the whole exchange: our upload, arm and start, the lockstep pair, the disarm
    for t in ("HEARTBEAT", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK", "COMMAND_LONG", "COMMAND_ACK",
              "HIL_ACTUATOR_CONTROLS", "HIL_STATE_QUATERNION"):
        assert seen.get(t, 0) > 0, f"{t} not in the tlog ({sorted(seen)})"
    assert seen["HIL_ACTUATOR_CONTROLS"] >= 3750


def test_an_experiment_crash_ends_the_flight_as_simulate_judges_it(tracker, tmp_path):
    """PID loses the step reference after motor 1's fault; the 2.6 m position-error limit is the experiment's
    (the plant does not know it): the ground sees it in the telemetry, the record gives the exact row."""
    argv = [*FAULT, "--controller", "pid", "--max-position-error", "2.6"]
    out = tmp_path / "crash"
    r = tracker.quadftc(["fly", *argv, "--out", str(out), "--no-plots", "--no-progress"], out)
    assert r.code == 1, r.stderr
    assert r.stdout.startswith("PID: CRASHED at t=11.260 s (position error beyond limit")
    assert_children_gone(out)
    s = json.loads((out / "summary.json").read_text())
    assert s["crash"] == {"time_s": 11.26, "reason": "position error beyond limit"}
    # The ground ends the flight on whichever it sees first: the position error in the 10 Hz telemetry, or (on a
    # loaded machine, where lockstep outruns the ground's reading) the plant's own crash 0.47 s later. Either way
    # the verdict is the record's.
    if "telemetry_crash_check" in s:
        assert "position error" in s["telemetry_crash_check"]
    else:
        assert s["plant_crash_report"].startswith("crash: ground impact at t=11.732")
    compare_with_simulate(out, argv)


def test_compare_flies_both_controllers_with_the_fault_acting(tracker, tmp_path):
    out = tmp_path / "cmp"
    r = tracker.quadftc(["compare", *FAULT, "--out", str(out), "--no-progress"], out)
    assert r.code == 0, r.stderr
    assert_children_gone(out)
    assert len(children_of(out)) == 4  # a plant and a companion per controller
    rep = json.loads((out / "compare.json").read_text())
    rows = {row["controller"]: row for row in rep["rows"]}
    assert set(rows) == {"cismc", "pid"}
    assert rows["cismc"]["verdict"] == "completed" and rows["cismc"]["exit_code"] == 0
    assert rows["pid"]["exit_code"] == 1  # the PID quadrotor hits the ground at 11.732 s
    md = (out / "compare.md").read_text()
    assert "| CISMC | completed |" in md and "| PID |" in md
    assert (out / "compare.png").stat().st_size > 10_000
    # the fault acted: from t = 10 s motor 1's cap is (1 - 0.3) w2max, before it the full w2max
    w2max = load_airframe("paper").w2_max
    d = FlightData.load_csv(out / "cismc" / "flight.csv")
    flown = np.isfinite(d.w2_cap[:, 0])
    before, after = flown & (d.t < 10.0), flown & (d.t >= 10.0)
    assert np.all(d.w2_cap[before, 0] == w2max) and np.all(d.w2_cap[after, 0] == (1 - 0.3) * w2max)
    assert np.all(d.w2_cap[flown, 1:] == w2max)
    assert np.any(d.w2[after, 0] == (1 - 0.3) * w2max)  # and motor 1 ran into it
    compare_with_simulate(out / "cismc", [*FAULT, "--controller", "cismc"])
    assert rows["cismc"]["equals_simulate"] == "yes (bit for bit)"
    # PID crashes by ground impact inside a period: judging it needs the plant's end-of-flight row
    compare_with_simulate(out / "pid", [*FAULT, "--controller", "pid"])
    assert rows["pid"]["verdict"] == "CRASHED" and rows["pid"]["crash_reason"] == "ground impact"


def test_a_vehicle_that_never_answers_is_exit_2_within_the_timeout(tracker, tmp_path):
    port = free_udp_port()  # nothing listens or sends there
    for url in (f"udpout:127.0.0.1:{port}", f"udpin:127.0.0.1:{port}"):
        r = tracker.quadftc(["fly", "--connect", url, "--heartbeat-timeout", "2", "--out", str(tmp_path / "x")],
                            timeout=60)
        assert r.code == 2
        assert f"could not fly: no vehicle answered on {url} within 2 s" in r.stderr  # and tracker's 60 s bound


BAD_PLANS = {
    "nan-latitude": ("items", 1, "params", 4, float("nan")),
    "latitude-out-of-range": ("items", 2, "params", 4, 91.0),
    "unknown-frame": ("items", 0, "frame", None, 99),
}


def _bad_plan(tmp_path: Path, case: str) -> Path:
    src = json.loads((Path(__file__).resolve().parents[2] / "missions" / "square.plan").read_text())
    path = tmp_path / f"{case}.plan"
    if case == "empty":
        src["mission"]["items"] = []
    else:
        _, i, key, j, value = BAD_PLANS[case]
        if j is None:
            src["mission"]["items"][i][key] = value
        else:
            src["mission"]["items"][i][key][j] = value
    path.write_text(json.dumps(src))
    return path


@pytest.mark.parametrize("case", [*BAD_PLANS, "empty"])
def test_a_bad_mission_file_is_refused_before_anything_is_sent(tracker, tmp_path, case):
    bad = _bad_plan(tmp_path, case)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    try:
        port = listener.getsockname()[1]
        out = tmp_path / "out"
        r = tracker.quadftc(["fly", "--mission", str(bad), "--connect", f"udpout:127.0.0.1:{port}", "--out",
                             str(out)], timeout=60)
        assert r.code == 2
        line = r.stderr.strip().splitlines()[-1]
        assert line.startswith(f"quadftc fly: {bad}"), line
        listener.setblocking(False)
        with pytest.raises(BlockingIOError):
            listener.recvfrom(65535)  # not one datagram
    finally:
        listener.close()
    # without --connect: no process is started either
    r = tracker.quadftc(["fly", "--mission", str(bad), "--out", str(out)], timeout=60)
    assert r.code == 2 and str(bad) in r.stderr
    assert not out.exists()


def _wait_for(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


def _start_long_flight(tracker, out: Path) -> subprocess.Popen[str]:
    p = tracker.popen([sys.executable, "-m", "quadftc", "fly", "--duration", "600", "--wall-timeout", "600",
                       "--out", str(out), "--no-plots", "--no-progress"], out)
    _wait_for(lambda: ((out / "plant.csv").exists() and (out / "plant.csv").stat().st_size > 0) or
              p.poll() is not None, 120, "the mission to start")
    assert p.poll() is None, p.communicate()[1]
    return p


def test_sigterm_mid_flight_stops_both_processes(tracker, tmp_path):
    out = tmp_path / "term"
    p = _start_long_flight(tracker, out)
    kids = children_of(out)
    assert all(pid_running(k["pid"]) for k in kids)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 143, err
    assert "quadftc fly: interrupted (SIGTERM); the plant and companion were stopped" in err
    assert_children_gone(out, timeout_s=0.5)  # reaped before quadftc exited


def test_ctrl_c_mid_flight_stops_both_processes(tracker, tmp_path):
    out = tmp_path / "int"
    p = _start_long_flight(tracker, out)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130, err
    assert "quadftc fly: interrupted (SIGINT); the plant and companion were stopped" in err
    assert_children_gone(out, timeout_s=0.5)


def test_children_die_with_a_killed_quadftc(tracker, tmp_path):
    """SIGKILL gives quadftc no chance to clean up: the children's parent-death signal stops them."""
    out = tmp_path / "kill"
    p = _start_long_flight(tracker, out)
    p.kill()
    p.wait(10)
    assert_children_gone(out, timeout_s=10.0)


def test_sigterm_while_the_daemons_start_stops_them_too(tracker, tmp_path):
    out = tmp_path / "early"
    p = tracker.popen([sys.executable, "-m", "quadftc", "fly", "--out", str(out), "--no-plots", "--no-progress"], out)
    _wait_for(lambda: len(children_of(out)) == 2 if (out / "logs" / "processes.json").exists() else
              p.poll() is not None, 60, "both daemons to be started")
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 143, err
    assert_children_gone(out, timeout_s=0.5)
    assert not (out / "summary.json").exists()


def test_an_aftc_config_reaches_the_companion(tracker, tmp_path):
    """``--aftc-config`` is forwarded to the companion: with fault detection from the attitude residual instead of
    the ESC rpm, the stack flight is still simulate's with the same file, and its report names that source."""
    from quadrotor.resources import configs_dir

    text = (configs_dir() / "controllers" / "aftc.yaml").read_text()
    assert "  source: esc " in text
    cfg = tmp_path / "aftc-residual.yaml"
    cfg.write_text(text.replace("  source: esc ", "  source: residual "))
    argv = ["--controller", "aftc", "--airframe", "physical", "--gamma", "0.6", "--fault-time", "3", "--duration", "8",
            "--aftc-config", str(cfg)]
    out = tmp_path / "fly"
    r = tracker.quadftc(["fly", *argv, "--out", str(out), "--no-plots"], out)
    assert r.code in (0, 1), r.stderr
    summary = json.loads((out / "summary.json").read_text())
    rep = summary["aftc"]
    assert rep["fdi_source"] == "residual" and rep["residual"] is not None and rep["detected"] == rep["residual"], rep
    compare_with_simulate(out, argv)


def test_fly_with_a_signed_companion_link_equals_simulate(tracker, tmp_path):
    """``--signing-key``: the plant and companion fly starts sign their link (the hand-packed lockstep frames too);
    every frame on it is signed, none was refused, and the flight is still simulate's, bit for bit."""
    key_file = tmp_path / "companion.key"
    key_file.write_text("ab" * 32 + "\n")
    argv = ["--duration", "6"]
    out = tmp_path / "fly"
    r = tracker.quadftc(["fly", *argv, "--signing-key", f"@{key_file}", "--out", str(out), "--no-plots",
                         "--no-progress"], out)
    assert r.code == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plant_links"]["companion"]["rx_rejected_unsigned"] == 0
    assert summary["companion_link"]["rx_rejected_unsigned"] == 0
    compare_with_simulate(out, argv)
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(out / "plant.tlog"), dialect="common")
    signed = {"HIL_ACTUATOR_CONTROLS": [0, 0], "HIL_STATE_QUATERNION": [0, 0], "ATTITUDE": [0, 0]}
    for _ in range(200_000):
        m = log.recv_match(type=list(signed))
        if m is None:
            break
        if m.get_type() == "ATTITUDE" and m.get_srcComponent() != 1:
            continue
        signed[m.get_type()][m.get_msgbuf()[2] & 1] += 1  # the incompat flag of a signed frame
    log.close()
    # the GCS link is not signed (no --signing-key for the plant): only the companion link's frames are
    assert signed["HIL_ACTUATOR_CONTROLS"] == [0, signed["HIL_ACTUATOR_CONTROLS"][1]]
    assert signed["HIL_ACTUATOR_CONTROLS"][1] >= 1500 and signed["HIL_STATE_QUATERNION"][1] >= 1500
    r = tracker.quadftc(["fly", *argv, "--signing-key", f"@{tmp_path / 'missing.key'}", "--out", str(out)], out)
    assert r.code == 2 and r.stderr.count("\n") == 1 and "missing.key" in r.stderr, r.stderr
