"""Bad input on MQTT during a flight: a bounded burst of garbage and mutated commands on
``quadftc/1/cmd`` while ``quadftc fly --mqtt`` flies the square in lockstep. Nothing crashes, every message is
refused and counted (its ``error`` event rate-limited), and the flight is still ``quadftc simulate``'s, bit for bit."""

from __future__ import annotations

import contextlib
import json
import random
import shutil
import socket
import subprocess
import threading
import time

import pytest
from ground_stack import compare_with_simulate

from companion.commands import CommandError, parse_command
from support.ports import free_tcp_port

pytestmark = [pytest.mark.processes, pytest.mark.broker]

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
N_GARBAGE = 300
VALID = [{"cmd": "inject_fault", "motor": 1, "gamma": 0.3, "onset_s": 5.0}, {"cmd": "set_controller", "law": "pid"},
         {"cmd": "clear_fault"}, {"cmd": "disarm", "force": True}]


def _mutations(rng: random.Random, n: int) -> list[bytes]:
    """Garbage of every kind the parser must refuse; each one checked to be refused before it is sent."""
    bad_values = [None, True, "1", [], {}, -1, 7, 1e308, float("nan"), float("inf"), "hard-over\x00", 2**70]
    out: list[bytes] = []
    while len(out) < n:
        kind = rng.randrange(7)
        base = dict(rng.choice(VALID))
        if kind == 0:
            p = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))  # random bytes
        elif kind == 1:
            s = json.dumps(base)
            p = s[: rng.randrange(1, len(s))].encode()  # truncated JSON
        elif kind == 2:
            key = rng.choice([k for k in base if k != "cmd"] or ["cmd"])
            base[key] = rng.choice(bad_values)  # a field of the wrong type or out of range
            p = json.dumps(base).encode()
        elif kind == 3:
            base[rng.choice(["motors", "Gamma", "x", "law2"])] = 1  # an unknown field
            p = json.dumps(base).encode()
        elif kind == 4:
            base["cmd"] = rng.choice(["arm", "INJECT_FAULT", "", "takeoff", 3, None])  # an unknown command
            p = json.dumps(base).encode()
        elif kind == 5:
            p = json.dumps(rng.choice([[base], "inject_fault", 42, None])).encode()  # JSON, not an object
        else:
            p = b'{"cmd": "inject_fault", "motor": 1, "gamma": 0.3, "pad": "' + b"x" * 5000 + b'"}'  # too long
        with contextlib.suppress(CommandError):
            parse_command(p)
            continue  # a mutation that happens to be a valid command is not garbage
        out.append(p)
    return out


@pytest.fixture
def broker(tmp_path):
    port = free_tcp_port()
    conf = tmp_path / "mosquitto.conf"
    conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
    log = (tmp_path / "mosquitto.log").open("w")
    p = subprocess.Popen([MOSQUITTO, "-c", str(conf)], stdout=log, stderr=subprocess.STDOUT)
    log.close()
    try:
        deadline = time.monotonic() + 5.0
        while True:
            assert p.poll() is None, f"mosquitto exited: {(tmp_path / 'mosquitto.log').read_text()}"
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.2):
                break
            assert time.monotonic() < deadline, "mosquitto did not listen within 5 s"
            time.sleep(0.02)
        yield port
    finally:
        p.kill()
        p.wait(10)


class _Client:
    """paho in its own thread: records the companion's events, publishes the garbage once the mission runs."""

    def __init__(self, port: int, garbage: list[bytes]) -> None:
        import paho.mqtt.client as mqtt

        self.events: list[dict] = []
        self.garbage = garbage
        self.published_at_t: list[float] = []
        self.lock = threading.Lock()
        self.started = threading.Event()
        self.subscribed = threading.Event()
        self.c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"garbage-{port}")
        self.c.on_connect = lambda c, u, f, rc, p=None: c.subscribe("quadftc/1/events", qos=1)
        self.c.on_subscribe = lambda c, u, mid, rc, p=None: self.subscribed.set()
        self.c.on_message = self._on_message
        self.c.connect("127.0.0.1", port, keepalive=5)
        self.c.loop_start()
        assert self.subscribed.wait(10.0), "the test's MQTT client could not subscribe within 10 s"
        self.thread = threading.Thread(target=self._publish, daemon=True)
        self.thread.start()

    def _on_message(self, client, userdata, msg) -> None:
        e = json.loads(msg.payload)
        with self.lock:
            self.events.append(e)
        if e.get("event") == "mission_started":
            self.started.set()

    def _publish(self) -> None:
        if not self.started.wait(120.0):
            return
        for i, p in enumerate(self.garbage):
            self.c.publish("quadftc/1/cmd", p, qos=1)
            if i % 20 == 19:
                time.sleep(0.01)  # a burst, but one the companion's event queue can mostly carry

    def close(self) -> None:
        self.started.set()
        self.thread.join(10.0)
        self.c.loop_stop()
        self.c.disconnect()


def test_garbage_commands_during_a_flight_change_nothing(tracker, tmp_path, broker):
    garbage = _mutations(random.Random(6), N_GARBAGE)
    client = _Client(broker, garbage)
    try:
        argv = ["--duration", "12"]
        out = tmp_path / "fly"
        r = tracker.quadftc(["fly", *argv, "--mqtt", f"mqtt://127.0.0.1:{broker}", "--out", str(out), "--no-plots",
                             "--no-progress"], out)
        assert r.code == 0, r.stderr[-3000:]
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:  # the last error events may still be on their way
            with client.lock:
                errors = [e for e in client.events if e.get("event") == "error" and e.get("source") == "command"]
            if sum(1 + e.get("suppressed", 0) for e in errors) >= N_GARBAGE - 20:  # the last ones may be unannounced
                break
            time.sleep(0.05)
    finally:
        client.close()
    assert client.started.is_set(), "the companion never announced mission_started on MQTT"
    # every one was counted as refused; the error events are rate-limited (a burst of garbage costs the broker link
    # a bounded number of them, each saying how many went unannounced before it), and each is logged
    cmds = json.loads((out / "companion-stats.json").read_text())["commands"]
    assert cmds["received"] == cmds["malformed"] == N_GARBAGE and cmds["accepted"] == 0, cmds
    assert cmds["error_events"] + cmds["suppressed_events"] == N_GARBAGE
    logged = (out / "logs" / "companion.log").read_text().count("event error {'source': 'command'")
    assert logged == cmds["error_events"], f"{logged} error events logged, {cmds['error_events']} sent"
    assert 0 < len(errors) <= cmds["error_events"] < N_GARBAGE
    in_flight = [e["t"] for e in errors if e.get("t") is not None and 0.0 < e["t"] < 12.0]
    assert len(in_flight) > len(errors) // 2, "the garbage did not arrive during the flight"
    kinds = {e["event"] for e in client.events}
    assert not kinds & {"fault_injected", "fault_cleared", "controller_switched", "disarm_requested"}, kinds
    summary = json.loads((out / "summary.json").read_text())
    assert summary["process_exit_codes"] == {"companion": 0, "plant": 0}
    compare_with_simulate(out, argv)
