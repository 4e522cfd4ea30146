"""Secure by default on the MQTT command path (issue 26), as an attacker on this machine would try it, through real
processes and a real Mosquitto:

- the issue's repro: a companion started with ``--mqtt mqtt://127.0.0.1:PORT`` against a broker that lets anyone
  in. An anonymous forced disarm at mission time 20 s, a gamma 1 fault and a law switch are all refused (one
  error event each, with the reason), and the flight is the in-process flight bit for bit;
- the standalone gap: the same with a broker that authenticates, but no ``--command-key``: refused as unsigned;
- the compose deployment's companion, run with the compose file's own flags, credentials made by
  docker/auth-init.sh and the compose broker's configuration: unsigned, tampered, replayed, stale and unforced
  commands refused and counted; the ground's signed commands (``quadftc command``) obeyed, a forced disarm last.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from companion_stack import start_flight
from flight_records import in_process_flight, read_plant_record
from mqtt_subscriber import Subscriber

from mavframe import signing_key
from mavframe.command_signature import signed_command
from quadrotor.protocol import VehicleEvent
from support.ports import free_tcp_port
from support.processes import REPO, child_env

pytestmark = [pytest.mark.processes, pytest.mark.broker]
ARMED = 128
DANGEROUS = [{"cmd": "disarm", "force": True, "id": "a1"},
             {"cmd": "inject_fault", "motor": 1, "gamma": 1.0, "force": True, "id": "a2"},
             {"cmd": "set_controller", "law": "pid", "force": True, "id": "a3"}]
OBEYED = {"disarm_requested", "fault_injected", "fault_cleared", "controller_switched"}


def _refusals(sub: Subscriber, reason: str) -> list[dict]:
    return [e for e in sub.events("error") if e.get("source") == "command" and e.get("reason") == reason]


def test_an_anonymous_session_obeys_no_command_and_the_flight_is_unchanged(procs):
    port = free_tcp_port()
    procs.mosquitto(port)  # allow_anonymous true: anyone may publish on quadftc/1/cmd
    attacker = Subscriber(port)
    f = start_flight(procs, companion_args=("--mqtt", f"mqtt://127.0.0.1:{port}"))
    try:
        # the warning at start, as a log line and an event, saying how to enable commands
        start = attacker.wait(lambda: [e for e in attacker.events("error") if e.get("source") == "mqtt"], 15.0,
                              "the start's error event")[0]
        assert start["reason"] == "anonymous" and "--mqtt-allow-anonymous-commands" in start["message"]
        assert "MQTT commands disabled" in f.companion.log()
        f.start_mission()
        f.fly_until(20.0)
        for cmd in DANGEROUS:
            attacker.publish("quadftc/1/cmd", json.dumps(cmd), wait_s=5.0)
        refused = attacker.wait(lambda: len(_refusals(attacker, "anonymous")) >= 3 and _refusals(attacker, "anonymous"),
                                10.0, "three refusals")
        assert sorted(e["id"] for e in refused) == ["a1", "a2", "a3"]
        assert all("--mqtt-allow-anonymous-commands" in e["message"] for e in refused)
        f.fly_until(f.gcs.last_time_ms / 1000 + 5.0)  # well past the commands: still flying
        assert f.gcs.heartbeat.base_mode & ARMED
        f.finish()
    finally:
        f.gcs.close()
        attacker.close()
    assert not {e["event"] for _, e in attacker.of("/events")} & OBEYED
    assert not f.gcs.saw(VehicleEvent.CRASH, VehicleEvent.FAULT_ONSET)
    cmds = json.loads(f.stats_path.read_text())["commands"]
    assert cmds["received"] == cmds["anonymous"] == 3 and cmds["accepted"] == 0, cmds
    # no command changed anything: the flight is the clean in-process flight, bit for bit, past the 20 s disarm
    _header, rec, _ = read_plant_record(f.plant_record)
    assert rec[-1, 0] * 1e-6 > 25.0
    xs, w2s, _, _ = in_process_flight(len(rec))
    np.testing.assert_array_equal(rec[:, 1:13], xs)
    np.testing.assert_array_equal(rec[:, 13:17], w2s)


def test_an_authenticated_session_without_a_key_obeys_no_command_and_the_flight_is_unchanged(procs):
    """The standalone gap: a broker that authenticates (the companion's own user, the ACL) but a companion started
    without --command-key. The operator's commands are unsigned, and a taken or misconfigured broker could forward
    anyone's: all refused as unsigned, the flight the in-process one bit for bit."""
    port = free_tcp_port()
    pw = procs.mosquitto_auth(port)
    pw_file = procs.tmp / "companion.pass"
    pw_file.write_text(pw["companion"] + "\n")
    operator = Subscriber(port, username="operator", password=pw["operator"])
    f = start_flight(procs, companion_args=("--mqtt", f"mqtt://companion@127.0.0.1:{port}",
                                            "--mqtt-password-file", str(pw_file)))
    try:
        start = operator.wait(lambda: [e for e in operator.events("error") if e.get("source") == "mqtt"], 15.0,
                              "the start's error event")[0]
        assert start["reason"] == "unsigned" and "--command-key" in start["message"]
        assert "--mqtt-allow-unsigned-commands" in start["message"]
        assert "MQTT commands disabled" in f.companion.log()
        f.start_mission()
        f.fly_until(20.0)
        for cmd in DANGEROUS:
            operator.publish("quadftc/1/cmd", json.dumps(cmd), wait_s=5.0)
        refused = operator.wait(lambda: len(_refusals(operator, "unsigned")) >= 3 and _refusals(operator, "unsigned"),
                                10.0, "three refusals")
        assert sorted(e["id"] for e in refused) == ["a1", "a2", "a3"]
        assert all("--mqtt-allow-unsigned-commands" in e["message"] for e in refused)
        f.fly_until(f.gcs.last_time_ms / 1000 + 5.0)
        assert f.gcs.heartbeat.base_mode & ARMED
        f.finish()
    finally:
        f.gcs.close()
        operator.close()
    assert not {e["event"] for _, e in operator.of("/events")} & OBEYED
    assert not f.gcs.saw(VehicleEvent.CRASH, VehicleEvent.FAULT_ONSET)
    assert "--mqtt-allow-unsigned-commands:" not in f.companion.log()  # no lab-bench warning: none was given
    cmds = json.loads(f.stats_path.read_text())["commands"]
    assert cmds["received"] == cmds["unsigned"] == 3 and cmds["accepted"] == 0, cmds
    _header, rec, _ = read_plant_record(f.plant_record)
    assert rec[-1, 0] * 1e-6 > 25.0
    xs, w2s, _, _ = in_process_flight(len(rec))
    np.testing.assert_array_equal(rec[:, 1:13], xs)
    np.testing.assert_array_equal(rec[:, 13:17], w2s)


def _compose_companion_flags(port: int, secrets: Path) -> list[str]:
    """The compose companion's flags as the compose file has them (defaults of its ${VAR:-default}), pointed at
    this test's broker and secrets; the link, record and stats are the test harness's."""
    compose = yaml.safe_load((REPO / "docker" / "docker-compose.yml").read_text())
    script = compose["services"]["companion"]["command"][-1]
    script = re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", script)
    argv = shlex.split(script.split("exec companion", 1)[1])
    assert "--mqtt-allow-anonymous-commands" not in argv and "--mqtt-allow-unsigned-commands" not in argv
    out: list[str] = []
    for flag, value in zip(argv[::2], argv[1::2], strict=True):
        if flag in ("--connect", "--record"):
            continue
        out += [flag, value.replace("broker:1883", f"127.0.0.1:{port}").replace("/secrets/", f"{secrets}/")]
    return out


def _compose_broker(procs, port: int) -> tuple[Path, Path]:
    """docker/auth-init.sh's credentials in two folders, and Mosquitto with docker/mosquitto.conf on them."""
    import getpass

    auth, secrets = procs.tmp / "auth", procs.tmp / "secrets"
    auth.mkdir()
    secrets.mkdir()
    made = {}
    for _ in range(2):  # a second start (a restart, another `up`) keeps what the first made
        subprocess.run(["sh", str(REPO / "docker" / "auth-init.sh")], check=True, timeout=60, capture_output=True,
                       env={"PATH": "/usr/bin:/bin:/usr/sbin:/sbin", "AUTH_DIR": str(auth),
                            "SECRETS_DIR": str(secrets)})
        kept, made = made, {p.name: p.read_bytes() for p in [*auth.iterdir(), *secrets.iterdir()]}
    assert made == kept and {"command.key", "link.key", "companion.pass", "operator.pass"} <= set(made)
    conf = (REPO / "docker" / "mosquitto.conf").read_text()
    conf = conf.replace("listener 1883", f"listener {port} 127.0.0.1")
    conf = conf.replace("/mosquitto/auth/", f"{auth}/").replace("/mosquitto/config/quadftc.acl",
                                                                 str(REPO / "docker" / "mosquitto.acl"))
    path = procs.tmp / "compose-mosquitto.conf"
    path.write_text(f"user {getpass.getuser()}\n{conf}")  # as root, it would drop to a user who cannot read these
    procs._broker(path, port)
    return auth, secrets


def _quadftc_command(port: int, auth: Path, secrets: Path, command: dict) -> dict:
    """The ground side: ``quadftc command`` as the operator, signed with the compose stack's command key."""
    r = subprocess.run([sys.executable, "-m", "quadftc", "command", "--mqtt", f"mqtt://operator@127.0.0.1:{port}",
                        "--mqtt-password-file", str(auth / "operator.pass"), "--command-key",
                        f"@{secrets / 'command.key'}", "--wait", "20", json.dumps(command)],
                       capture_output=True, text=True, timeout=60, env=child_env(), cwd=REPO)
    assert r.returncode in (0, 1), f"quadftc command: exit {r.returncode}\n{r.stderr}"
    return json.loads(r.stdout)


def test_the_compose_companion_obeys_only_signed_forced_commands_of_the_operator(procs):
    port = free_tcp_port()
    auth, secrets = _compose_broker(procs, port)
    key_text = (secrets / "command.key").read_text().strip()
    assert re.fullmatch(r"[0-9a-f]{64}", key_text)
    key = signing_key(key_text)
    op = Subscriber(port, username="operator", password=(auth / "operator.pass").read_text().strip())
    flags = _compose_companion_flags(port, secrets)
    assert flags[flags.index("--mqtt") + 1] == f"mqtt://companion@127.0.0.1:{port}"  # not anonymous
    f = start_flight(procs, companion_args=tuple(flags),
                     plant_args=("--companion-signing-key", f"@{secrets / 'link.key'}"))
    topic = "quadftc/1/cmd"
    try:
        op.wait(lambda: op.of("/telemetry"), 15.0, "telemetry for the operator")
        f.start_mission()
        f.fly_until(5.0)
        now = time.time_ns() // 1000
        tampered = signed_command(key, topic, {"cmd": "disarm", "force": False, "id": "t"}, now, "x")
        attempts = [
            json.dumps({"cmd": "disarm", "force": True, "id": "u"}).encode(),  # unsigned
            tampered.replace(b'"force":false', b'"force":true'),  # changed after signing
            signed_command(bytes(32), topic, {"cmd": "disarm", "force": True, "id": "k"}, now + 1, "x"),  # other key
            signed_command(key, "quadftc/2/cmd", {"cmd": "disarm", "force": True, "id": "v"}, now + 2, "x"),
            signed_command(key, topic, {"cmd": "disarm", "force": True, "id": "s"}, now - 60_000_000, "x"),  # stale
            signed_command(key, topic, {"cmd": "inject_fault", "motor": 1, "gamma": 1.0, "id": "nf"}, now + 3, "x"),
            signed_command(key, topic, {"cmd": "set_controller", "law": "pid", "id": "ns"}, now + 4, "x"),
        ]
        for p in attempts:
            op.publish(topic, p, wait_s=5.0)
        # the broker's ACL: only the operator may publish commands (the companion's own user and the viewer not)
        for user in ("companion", "viewer"):
            pw = (secrets / "companion.pass" if user == "companion" else auth / "viewer.pass").read_text().strip()
            other = Subscriber(port, username=user, password=pw)
            try:
                other.publish(topic, signed_command(key, topic, {"cmd": "disarm", "force": True, "id": user},
                                                    now + 5, user), wait_s=5.0)
            finally:
                other.close()
        # a valid signed operator command (the ground side, quadftc command): obeyed
        ok = _quadftc_command(port, auth, secrets, {"cmd": "set_controller", "law": "pid", "force": True,
                                                    "id": "switch"})
        assert ok["event"] == "controller_switched" and ok["in_flight"] and ok["law"] == "pid", ok
        # a replay of a command that was obeyed: refused
        captured = signed_command(key, topic, {"cmd": "clear_fault", "id": "c"}, time.time_ns() // 1000, "x")
        op.publish(topic, captured, wait_s=5.0)
        op.wait(lambda: [e for e in op.events("fault_cleared") if e["id"] == "c"], 10.0, "the captured command")
        op.publish(topic, captured, wait_s=5.0)
        op.wait(lambda: _refusals(op, "replayed"), 10.0, "the replay's refusal")
        f.fly_until(f.gcs.last_time_ms / 1000 + 1.0)
        assert f.gcs.heartbeat.base_mode & ARMED, "a refused command disarmed the vehicle"
        # the forced disarm, signed: obeyed
        ev = _quadftc_command(port, auth, secrets, {"cmd": "disarm", "force": True, "id": "end"})
        assert ev["event"] == "disarm_requested" and ev["force"] is True
        f.gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                       and not m.base_mode & ARMED, 10.0, "a disarmed heartbeat")
        assert f.companion.terminate() == 0
    finally:
        f.gcs.close()
        op.close()
    reasons = {e["id"]: e["reason"] for e in op.events("error") if e.get("source") == "command"}
    assert reasons == {"u": "unsigned", "t": "bad_signature", "k": "bad_signature", "v": "bad_signature",
                       "s": "stale", "nf": "needs_force", "ns": "needs_force", "c": "replayed"}, reasons
    obeyed = sorted(e["id"] for _, e in op.of("/events") if e["event"] in OBEYED)
    assert obeyed == ["c", "end", "switch"], obeyed  # nothing from the companion's or the viewer's user
    cmds = json.loads(f.stats_path.read_text())["commands"]
    assert (cmds["unsigned"], cmds["bad_signature"], cmds["stale"], cmds["replayed"], cmds["needs_force"]) == \
        (1, 3, 1, 1, 2), cmds
    assert cmds["received"] == 11 and cmds["accepted"] == 3, cmds
    assert not f.gcs.saw(VehicleEvent.FAULT_ONSET)
