"""MQTT security (issue 17, finding 5), against a real Mosquitto configured as the compose broker (no anonymous
clients, a password file, docker/mosquitto.acl): an anonymous client and a viewer cannot command the vehicle, an
operator can; a flood of oversized, deeply nested and valid commands leaves telemetry flowing, every valid command
confirmed, and the refusals bounded."""

from __future__ import annotations

import itertools
import json
import threading
import time

import paho.mqtt.client as mqtt
import pytest
from companion_stack import start_flight
from mqtt_subscriber import Subscriber

from companion.commands import MAX_PAYLOAD
from quadrotor.protocol import VehicleEvent
from support.ports import free_tcp_port

pytestmark = [pytest.mark.processes, pytest.mark.broker]
ARMED = 128


NOT_AUTHORIZED = 135  # paho's reason code for CONNACK return code 5 (MQTT 3.1.1) / 0x87 (MQTT 5)


def _connect_result(port: int, username: str | None, password: str | None) -> int:
    """The CONNACK reason code a client gets (0 accepted), bounded wait."""
    got: list[int] = []
    done = threading.Event()
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"probe-{username}-{time.monotonic_ns()}")
    if username is not None:
        c.username_pw_set(username, password)

    def on_connect(_c, _u, _f, rc, _p=None):
        got.append(rc.value if hasattr(rc, "value") else int(rc))
        done.set()

    c.on_connect = on_connect
    c.connect("127.0.0.1", port, keepalive=5)
    c.loop_start()
    try:
        assert done.wait(10.0), "no CONNACK within 10 s"
    finally:
        c.loop_stop()
        c.disconnect()
    return got[0]


def test_anonymous_and_viewer_cannot_command_the_vehicle_an_operator_can(procs):
    port = free_tcp_port()
    pw = procs.mosquitto_auth(port)
    pw_file = procs.tmp / "companion.pass"
    pw_file.write_text(pw["companion"] + "\n")
    viewer = Subscriber(port, username="viewer", password=pw["viewer"])
    operator = Subscriber(port, username="operator", password=pw["operator"])
    f = start_flight(procs, companion_args=("--mqtt", f"mqtt://companion@127.0.0.1:{port}",
                                            "--mqtt-password-file", str(pw_file),
                                            "--mqtt-allow-unsigned-commands"))  # the broker's ACL alone decides
    try:
        viewer.wait(lambda: viewer.of("/telemetry"), 15.0, "telemetry for the viewer")
        f.start_mission()
        f.fly_until(2.0)
        # anonymous, and a known user with a wrong password: refused at CONNECT
        assert _connect_result(port, None, None) == NOT_AUTHORIZED
        assert _connect_result(port, "operator", "not-the-password") == NOT_AUTHORIZED
        assert _connect_result(port, "viewer", pw["viewer"]) == 0
        # the viewer publishes the commands that crashed or disarmed the vehicle before: the broker drops them
        for cmd in ({"cmd": "disarm", "force": True, "id": "v1"},
                    {"cmd": "inject_fault", "motor": 1, "gamma": 1.0, "id": "v2"}):
            viewer.publish("quadftc/1/cmd", json.dumps(cmd), wait_s=5.0)
        # a fence: the operator's malformed command is answered after anything the viewer's could have caused
        operator.publish("quadftc/1/cmd", json.dumps({"cmd": "warp", "id": "fence"}), wait_s=5.0)
        operator.wait(lambda: [e for e in operator.events("error") if e.get("id") == "fence"
                               or "warp" in e.get("message", "")], 10.0, "the fence's error event")
        f.fly_until(3.0)
        kinds = {e["event"] for _, e in operator.of("/events")}
        assert not kinds & {"disarm_requested", "fault_injected"}, kinds
        assert f.gcs.heartbeat.base_mode & ARMED, "the vehicle was disarmed"
        # the operator's disarm is obeyed
        operator.publish("quadftc/1/cmd", json.dumps({"cmd": "disarm", "force": True, "id": "op"}), wait_s=5.0)
        ev = operator.wait(lambda: operator.events("disarm_requested"), 10.0, "disarm_requested")
        assert ev[0]["id"] == "op"
        f.gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                       and not m.base_mode & ARMED, 10.0, "a disarmed heartbeat")
    finally:
        f.gcs.close()
        viewer.close()
        operator.close()
    assert not f.gcs.saw(VehicleEvent.CRASH)
    # the lab-bench switch is announced at start, with what it gives away
    assert "--mqtt-allow-unsigned-commands: commands on quadftc/1/cmd are obeyed unsigned" in f.companion.log()


N_ROUNDS = 10  # rounds of: BIG_PER_ROUND 1 MB payloads, NESTED_PER_ROUND deeply nested ones, one valid command
BIG_PER_ROUND = 5
NESTED_PER_ROUND = 20
BURST = 60  # then this many valid commands back to back
BURST_REFILL_S = 0.5  # then a pause (the companion's bucket: 10 per second, 20 at once)
GAP_BOUND_S = 0.5  # telemetry (20 Hz) may miss a few samples under the flood, never half a second


def test_a_command_flood_keeps_telemetry_flowing_and_valid_commands_confirmed(procs):
    port = free_tcp_port()
    pw = procs.mosquitto_auth(port)  # no max_packet_size in the broker: the companion's own limits must hold
    sub = Subscriber(port, username="viewer", password=pw["viewer"])
    flooder = Subscriber(port, username="operator", password=pw["operator"])
    f = start_flight(procs, companion_args=("--mqtt", f"mqtt://companion:{pw['companion']}@127.0.0.1:{port}",
                                            "--mqtt-allow-unsigned-commands"))
    big = b'{"cmd":"clear_fault","pad":"' + b"x" * (1 << 20) + b'"}'
    nested = b"[" * (MAX_PAYLOAD - 100)
    try:
        sub.wait(lambda: sub.of("/telemetry"), 15.0, "telemetry")
        f.start_mission()
        f.fly_until(1.0)
        t0 = time.monotonic()
        for i in range(N_ROUNDS):
            for _ in range(BIG_PER_ROUND):
                flooder.publish("quadftc/1/cmd", big)
            for _ in range(NESTED_PER_ROUND):
                flooder.publish("quadftc/1/cmd", nested)
            flooder.publish("quadftc/1/cmd", json.dumps({"cmd": "clear_fault", "id": i}), wait_s=30.0)
            time.sleep(0.1)  # valid commands at 10 per second, within the rate limit
        for i in range(BURST):
            flooder.publish("quadftc/1/cmd", json.dumps({"cmd": "clear_fault", "id": f"b{i}"}))
        flooder.publish("quadftc/1/cmd", b"{}", wait_s=30.0)
        t1 = time.monotonic()
        sub.wait(lambda: {e["id"] for e in sub.events("fault_cleared")} >= set(range(N_ROUNDS)), 30.0,
                 "every interleaved valid command confirmed")
        # a last command once the burst's accepted commands have been confirmed (none for a second; they go to the
        # vehicle in turn) and the bucket has refilled: when this one is confirmed, every accepted one is
        quiet_since, seen = time.monotonic(), -1
        deadline = quiet_since + 30.0
        while time.monotonic() < deadline and time.monotonic() - quiet_since < 1.0:
            n = len(sub.events("fault_cleared"))
            if n != seen:
                quiet_since, seen = time.monotonic(), n
            time.sleep(0.05)
        time.sleep(BURST_REFILL_S)
        flooder.publish("quadftc/1/cmd", json.dumps({"cmd": "clear_fault", "id": "last"}), wait_s=30.0)
        sub.wait(lambda: [e for e in sub.events("fault_cleared") if e["id"] == "last"], 30.0, "the last command")
        done = [e["id"] for e in sub.events("fault_cleared")]
        f.fly_until(f.gcs.last_time_ms / 1000 + 1.0)
        assert f.companion.alive()
        f.finish()
    finally:
        f.gcs.close()
        sub.close()
        flooder.close()
    flood_s = t1 - t0
    # telemetry kept coming: no gap of half a second while the flood ran (by the companion's own stamps)
    stamps = [p["wall_time"] for t, p in sub.of("/telemetry") if t0 <= t <= t1 + 0.5]
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    print(f"telemetry during the flood: {len(stamps)} messages, largest gap {max(gaps):.3f} s")
    assert len(stamps) >= 10 * flood_s and max(gaps) < GAP_BOUND_S
    log = f.companion.log()
    assert "Traceback" not in log and "RecursionError" not in log
    stats = json.loads(f.stats_path.read_text())
    cmds = stats["commands"]
    burst_ok = [i for i in done if isinstance(i, str) and i.startswith("b")]
    print(f"flood {flood_s:.2f} s; burst accepted {len(burst_ok)} of {BURST}; commands {cmds}")
    # the 1 MB payloads never reached the companion: its MQTT 5 CONNECT says Maximum Packet Size 16 KB, so the
    # broker drops them; the nested ones and the "{}" did, and were refused
    garbage = N_ROUNDS * NESTED_PER_ROUND + 1
    valid = N_ROUNDS + BURST + 1
    assert cmds["received"] == garbage + valid and cmds["malformed"] == garbage
    assert cmds["accepted"] + cmds["rate_limited"] + cmds["busy"] == valid
    # every command accepted was confirmed, once; the burst was cut to what the bucket holds
    assert sorted(map(str, done)) == sorted(map(str, set(done))) and len(done) == cmds["accepted"]
    assert 1 <= len(burst_ok) <= 20 + 5 and cmds["rate_limited"] + cmds["busy"] >= BURST - 25
    # the refusals' events are bounded (not one per message), and say how many were not announced
    errors = [e for e in sub.events("error") if e.get("source") == "command"]
    assert 0 < len(errors) <= 20 + 5 * (time.monotonic() - t0), len(errors)
    assert sum(e.get("suppressed", 0) for e in errors) <= cmds["suppressed_events"]
    assert cmds["error_events"] + cmds["suppressed_events"] == garbage + cmds["rate_limited"] + cmds["busy"]
