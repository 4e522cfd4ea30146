"""MQTT against a real Mosquitto started by the test: telemetry, events, commands, a broker that dies and comes back."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from companion_stack import start_flight
from flight_records import in_process_flight, read_plant_record
from mqtt_subscriber import Subscriber

from companion.record import read_record
from quadrotor.fault import Fault
from quadrotor.protocol import VehicleEvent
from support.ports import free_tcp_port

pytestmark = [pytest.mark.processes, pytest.mark.broker]
TELEMETRY_KEYS = {"t", "t_us", "wall_time", "position", "velocity", "attitude", "rates", "reference", "u_cmd", "u",
                  "w2", "w2_normalised", "fault", "controller", "armed", "flying", "mission", "loop"}


ONSET_S = 30.0  # the injected fault's onset, mission seconds
# these flights' broker is anonymous and their commands unsigned: a lab bench, where the companion obeys commands
# only when told to, both times
ANON = "--mqtt-allow-anonymous-commands"
UNSIGNED = "--mqtt-allow-unsigned-commands"


def test_telemetry_commands_fault_and_a_broker_restart_leave_the_flight_bit_identical(procs):
    port = free_tcp_port()
    broker = procs.mosquitto(port)  # raises (the test fails) if Mosquitto cannot start
    sub = Subscriber(port)
    f = start_flight(procs, companion_args=("--mqtt", f"mqtt://127.0.0.1:{port}", ANON, UNSIGNED))
    try:
        sub.wait(lambda: sub.of("/telemetry"), 15.0, "telemetry before the flight")
        # the companion read the vehicle's fault parameters at connection: no fault yet
        sub.wait(lambda: [p for _, p in sub.of("/telemetry") if p["fault"]["known"] and p["fault"]["motor"] == 0
                          and p["fault"]["onset_s"] == 10.0], 10.0, "telemetry that knows the vehicle's fault state")
        # malformed commands: an error event each, nothing else changes
        for bad in (b"{not json", b'{"cmd":"inject_fault","motor":9,"gamma":0.5}', b'{"cmd":"warp"}'):
            sub.publish("quadftc/1/cmd", bad)
        sub.wait(lambda: len([e for e in sub.events("error") if e.get("source") == "command"]) >= 3, 10.0,
                 "three error events")
        f.start_mission()
        f.fly_until(0.5)
        # onset well after the command: lockstep outruns the wall clock (30x: ~1 s of wall time to the onset), and
        # the confirmation takes wall time
        sub.publish("quadftc/1/cmd", json.dumps({"cmd": "inject_fault", "motor": 1, "gamma": 0.3, "onset_s": ONSET_S,
                                                 "id": "f1", "force": True}))
        done = sub.wait(lambda: sub.events("fault_injected"), 10.0, "fault_injected")[0]
        assert done["id"] == "f1" and done["t"] < ONSET_S  # confirmed by the plant before the onset
        assert done["params"]["SIM_FAULT_MOT"] == 1.0 and done["params"]["SIM_FAULT_GAMMA"] == float(np.float32(0.3))
        f.fly_until(3.0)
        broker.kill()  # the broker dies mid-flight
        f.fly_until(6.0)
        broker = procs.mosquitto(port)
        t_back = time.monotonic()
        sub.wait(lambda: sub.of("/telemetry", since=t_back), 15.0, "telemetry after the broker came back")
        f.fly_until(48.0)  # the square ends at 40 s, then holds: telemetry well after the onset
        f.finish()
    finally:
        f.gcs.close()
        sub.close()
    # the fault reached the plant: motor 1 capped at (1 - gamma) w2max from t = 20 s on
    header, rec, _ = read_plant_record(f.plant_record)
    cap1 = rec[:, header.index("w2_cap_1")]
    t = rec[:, 0] * 1e-6
    assert (cap1[t < ONSET_S] == 800.0).all()
    assert (cap1[t >= ONSET_S] == (1.0 - float(np.float32(0.3))) * 800.0).all()
    assert any("fault: motor 1 hard-over" in e["text"] for e in sub.events("fault_onset"))
    # and the whole flight equals the in-process loop with that fault, the broker outage notwithstanding
    n = len(rec)
    xs, w2s, _, _ = in_process_flight(n, fault=Fault.hard_over(1, float(np.float32(0.3)), ONSET_S))
    np.testing.assert_array_equal(rec[:, 1:13], xs)
    np.testing.assert_array_equal(rec[:, 13:17], w2s)
    stats = json.loads(f.stats_path.read_text())
    assert stats["mqtt"]["connects"] >= 2
    # telemetry parses and carries what the schema promises
    tel = [p for _, p in sub.of("/telemetry")]
    assert len(tel) > 20
    for p in tel:
        assert set(p) >= TELEMETRY_KEYS
        assert len(p["position"]) == 3 and len(p["w2"]) == 4 and len(p["u"]) == 4
    flying = [p for p in tel if p["flying"]]
    assert flying and all(p["controller"]["law"] == "cismc" for p in flying)
    late = [p for p in flying if p["t"] > ONSET_S + 1.0]
    assert late and late[-1]["fault"]["active"] and late[-1]["fault"]["motor"] == 1
    times = [t for t, _ in sub.of("/telemetry")]
    span = times[-1] - times[0]
    print(f"telemetry: {len(times)} messages in {span:.2f} s wall = {len(times) / span:.1f} Hz (20 Hz asked)")
    for name in ("connected", "armed", "mission_started", "mission_item_reached", "disarmed"):
        assert sub.events(name), name
    # The companion queued every event through the outage and dropped none. A subscriber can still miss one: the
    # restarted broker keeps no sessions, and an event the companion hands it before the subscriber has subscribed
    # again has nobody to go to (lockstep at 30x reaches the next item in ~0.1 s of wall time). What it gets is in
    # order, from the first item to the last.
    assert stats["mqtt"]["events_dropped"] == 0
    reached = [e["seq"] for e in sub.events("mission_item_reached")]
    assert reached == sorted(set(reached)) and reached[0] == 0 and reached[-1] == 4, reached


def test_controller_switch_in_flight_is_bumpless_and_disarm_commands_reach_the_plant(procs):
    port = free_tcp_port()
    procs.mosquitto(port)
    sub = Subscriber(port)
    f = start_flight(procs, companion_args=("--mqtt", f"mqtt://127.0.0.1:{port}", ANON, UNSIGNED))
    try:
        sub.wait(lambda: sub.of("/telemetry"), 15.0, "telemetry")
        f.start_mission()
        f.fly_until(12.0)
        sub.publish("quadftc/1/cmd", json.dumps({"cmd": "set_controller", "law": "pid", "force": True}))
        ev = sub.wait(lambda: sub.events("controller_switched"), 10.0, "controller_switched")[0]
        assert ev["in_flight"] and ev["law"] == "pid" and ev["previous"] == "cismc"
        f.fly_until(30.0)
        sub.publish("quadftc/1/cmd", json.dumps({"cmd": "disarm"}))  # refused in the air: it keeps flying
        ack = sub.wait(lambda: [e for e in sub.events("command_ack") if e["command"] == 400], 10.0, "COMMAND_ACK")
        assert ack[0]["result"] != 0
        f.fly_until(31.0)
        sub.publish("quadftc/1/cmd", json.dumps({"cmd": "disarm", "force": True}))
        f.gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                       and not m.base_mode & 128, 10.0, "a disarmed heartbeat")
        sub.wait(lambda: sub.events("disarmed"), 10.0, "the disarmed event")
        assert f.companion.terminate() == 0
        f.plant.terminate()
    finally:
        f.gcs.close()
        sub.close()
    assert not f.gcs.saw(VehicleEvent.CRASH)
    _header, rec, _ = read_plant_record(f.plant_record)
    x = rec[:, 1:13]
    k30 = 7500  # t = 30 s: the square's third corner (0, 1.5, 2)
    assert np.abs(x[k30, [6, 8, 10]] - [0.0, 1.5, 2.0]).max() < 0.3
    stats = json.loads(f.stats_path.read_text())
    (switch,) = stats["switches"]
    assert switch["from"] == "cismc" and switch["to"] == "pid" and 12_000_000 <= switch["t_us"] < 30_000_000
    t_c, v_c = read_record(f.companion_record)
    k = int(np.nonzero(t_c == switch["t_us"])[0][0])
    F_cmd, F_sat = v_c[:, 10], v_c[:, 14]
    assert abs(F_cmd[k] - F_sat[k - 1]) < 1e-9  # the new law's first thrust command = what the filter held
    assert abs(v_c[k, 13] - v_c[k - 1, 17]) < 1e-9  # tau_psi likewise (its PID has an integral term)


def test_fault_onset_and_crash_reach_mqtt_as_events(procs):
    """A dead motor (gamma = 1) injected in flight: the plant's fault onset and crash come out as MQTT events; the
    companion stops flying (zero outputs) and stays up."""
    from quadrotor.geodetic import Home
    from quadrotor.mission import items_from_points

    port = free_tcp_port()
    procs.mosquitto(port)
    sub = Subscriber(port)
    items = items_from_points([(0, 0, 0, 0), (5, 0, 0, 1.5), (10, 0, 0, 1.5)], Home())
    f = start_flight(procs, items, companion_args=("--mqtt", f"mqtt://127.0.0.1:{port}", ANON, UNSIGNED))
    try:
        sub.wait(lambda: sub.of("/telemetry"), 15.0, "telemetry")
        f.start_mission()
        f.fly_until(1.0)
        sub.publish("quadftc/1/cmd", json.dumps({"cmd": "inject_fault", "motor": 1, "gamma": 1.0, "onset_s": 3.0,
                                                 "force": True}))
        onset = sub.wait(lambda: sub.events("fault_onset"), 20.0, "fault_onset")[0]
        assert "motor 1 hard-over gamma 1" in onset["text"]
        crash = sub.wait(lambda: sub.events("crash"), 20.0, "crash")[0]
        assert crash["text"].startswith("crash: ")
        sub.wait(lambda: sub.events("mission_stopped"), 10.0, "mission_stopped")
        assert f.companion.alive()
        assert f.companion.terminate() == 0
    finally:
        f.gcs.close()
        sub.close()
    _, rec, _ = read_plant_record(f.plant_record)
    assert rec[-1, 0] * 1e-6 < 5.0  # it came down soon after the onset at 3 s


def test_tls_and_a_password_protected_broker(procs):
    """mqtts:// with --mqtt-ca against a Mosquitto that requires TLS and a user name and password."""
    import subprocess

    from companion_stack import make_tls_files, start_tls_broker

    ca, crt, key = make_tls_files(procs.tmp)
    passwd = procs.tmp / "passwd"
    subprocess.run(["mosquitto_passwd", "-b", "-c", str(passwd), "pilot", "s3cret"], check=True, timeout=30,
                   capture_output=True)
    port = free_tcp_port()
    start_tls_broker(procs, port, ca, crt, key, passwd)
    sub = Subscriber(port, ca=ca, username="pilot", password="s3cret")
    f = start_flight(procs, companion_args=("--mqtt", f"mqtts://pilot:s3cret@127.0.0.1:{port}", "--mqtt-ca", str(ca),
                                            UNSIGNED))
    try:
        tel = sub.wait(lambda: sub.of("/telemetry"), 20.0, "telemetry over TLS")
        assert set(tel[0][1]) >= TELEMETRY_KEYS
        sub.publish("quadftc/1/cmd", b'{"cmd":"clear_fault","id":"tls"}')  # commands come in over TLS too
        done = sub.wait(lambda: sub.events("fault_cleared"), 10.0, "fault_cleared over TLS")
        assert done[0]["id"] == "tls" and done[0]["params"] == {"SIM_FAULT_MOT": 0.0}
    finally:
        f.gcs.close()
        sub.close()
    log = f.companion.log()
    assert "MQTT connected to 127.0.0.1" in log


def test_aftc_fault_detection_is_announced(procs):
    """Law aftc reads the ESC telemetry the companion asks for; its detection of a capped motor becomes a
    fault_detected event, and its report goes into the --stats file."""
    from quadrotor.geodetic import Home
    from quadrotor.mission import items_from_points

    port = free_tcp_port()
    procs.mosquitto(port)
    sub = Subscriber(port)
    items = items_from_points([(0, 0, 0, 0), (4, 0, 0, 1.5), (10, 0, 0, 1.5)], Home())
    f = start_flight(procs, items, companion_args=("--mqtt", f"mqtt://127.0.0.1:{port}", "--controller", "aftc",
                                                   "--airframe", "physical"),
                     plant_args=("--airframe", "physical", "--fault-motor", "1", "--gamma", "0.7",
                                 "--fault-time", "5"))
    try:
        f.start_mission()
        ev = sub.wait(lambda: [e for e in sub.events("fault_detected") if e["motor"]], 60.0, "fault_detected")[0]
        assert ev["motor"] == 1 and 5.0 <= ev["time_s"] < 6.0 and ev["mode"] in ("reallocated", "relaxed-yaw")
        assert abs(ev["gamma_estimate"] - 0.7) < 0.1
        f.fly_until(10.0)
        f.finish()
    finally:
        f.gcs.close()
        sub.close()
    stats = json.loads(f.stats_path.read_text())
    assert stats["aftc"]["detected"]["motor"] == 1
    assert not f.gcs.saw(VehicleEvent.CRASH)
