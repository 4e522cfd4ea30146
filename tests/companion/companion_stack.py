"""Test harness for process-level flights: free loopback ports, the plant and companion as real processes, a small
pymavlink ground station, a Mosquitto broker, and the in-process reference loop."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import contextlib
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from quadrotor.geodetic import Home
from quadrotor.mission import MissionItem, items_from_points
from quadrotor.protocol import EVENT_VALUE_NAME
from support.ports import free_udp_port
from support.processes import REPO, child_env, stop_process

SQUARE_POINTS = [(0, 0, 0, 0), (10, 1.5, 0, 2), (20, 1.5, 1.5, 2), (30, 0, 1.5, 2), (40, 0, 0, 2)]
MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"


def square_items(home: Home | None = None) -> list[MissionItem]:
    return items_from_points(SQUARE_POINTS, home or Home())


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def alive(self) -> bool:
        return self.popen.poll() is None

    def terminate(self, timeout: float = 5.0) -> int | None:
        return stop_process(self.popen, timeout)

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait(5)


@dataclass
class Processes:
    """Owns every process a test starts; :meth:`close` ends them all (used in fixtures' finally)."""

    tmp: Path
    procs: list[Proc] = field(default_factory=list)

    def start(self, name: str, args: list[str]) -> Proc:
        log_path = self.tmp / f"{name}-{len(self.procs)}.log"
        f = log_path.open("wb")
        p = subprocess.Popen(args, stdout=f, stderr=subprocess.STDOUT, env=child_env(), cwd=self.tmp)
        f.close()
        proc = Proc(name, p, log_path)
        self.procs.append(proc)
        return proc

    def plant(self, gcs_port: int, companion_port: int, record: Path | None = None, *extra: str) -> Proc:
        args = [sys.executable, "-m", "sitl_plant", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
                "--companion", f"udpout:127.0.0.1:{companion_port}", "--log-level", "INFO"]
        if record is not None:
            args += ["--record", str(record)]
        return self.start("plant", args + list(extra))

    def companion(self, port: int, *extra: str) -> Proc:
        args = [sys.executable, "-m", "companion", "--connect", f"udpin:127.0.0.1:{port}", "--log-level", "INFO"]
        return self.start("companion", args + list(extra))

    def _broker(self, conf: Path, port: int) -> Proc:
        """Mosquitto with ``conf``, once it accepts connections on ``port`` (bounded: 5 s)."""
        p = self.start("mosquitto", [MOSQUITTO, "-c", str(conf)])
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            if p.popen.poll() is not None:
                raise RuntimeError(f"mosquitto exited: {p.log()}")
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return p
            time.sleep(0.02)
        p.kill()
        raise RuntimeError(f"mosquitto did not listen on {port} within 5 s: {p.log()}")

    def mosquitto(self, port: int) -> Proc:
        conf = self.tmp / f"mosquitto-{port}.conf"
        conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
        return self._broker(conf, port)

    def mosquitto_auth(self, port: int, extra: str = "") -> dict[str, str]:
        """A Mosquitto that authenticates and authorises as the compose broker does: allow_anonymous false, a
        password file with the three roles' users (companion, operator, viewer; random passwords, returned by user
        name) and the repository's ACL, docker/mosquitto.acl."""
        import getpass
        import secrets

        passwd = self.tmp / f"passwd-{port}"
        users = {u: secrets.token_hex(8) for u in ("companion", "operator", "viewer")}
        for i, (user, pw) in enumerate(users.items()):
            subprocess.run(["mosquitto_passwd", "-b", *(["-c"] if i == 0 else []), str(passwd), user, pw],
                           check=True, timeout=30, capture_output=True)
        conf = self.tmp / f"mosquitto-auth-{port}.conf"
        # as root, Mosquitto would drop to user "mosquitto", who cannot read the test's files
        conf.write_text(f"user {getpass.getuser()}\nlistener {port} 127.0.0.1\nallow_anonymous false\n"
                        f"password_file {passwd}\nacl_file {REPO / 'docker' / 'mosquitto.acl'}\npersistence false\n"
                        f"{extra}")
        self._broker(conf, port)
        return users

    def close(self) -> None:
        for p in reversed(self.procs):
            p.terminate()


class Gcs:
    """A minimal ground station on ``udpin:127.0.0.1:PORT`` (the plant's GCS link sends here)."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                               dialect="common")
        self.statustexts: list[str] = []
        self.events: list[tuple[int, int]] = []  # the vehicle's events: (code, time_boot_ms), quadrotor.protocol
        self.reached: list[int] = []
        self.last_time_ms = 0  # mission time: the vehicle's boot-time stamps minus its FLIGHT_T0
        self.flight_t0_ms: int | None = None
        self.heartbeat: Any = None

    def close(self) -> None:
        self.conn.close()

    def saw(self, *kinds: int) -> bool:
        """Whether the vehicle announced any of these events (by code, whatever its words)."""
        return any(code in kinds for code, _ in self.events)

    def _note(self, m: Any) -> None:
        t = m.get_type()
        if t == "STATUSTEXT":
            self.statustexts.append(m.text)
        elif t == "NAMED_VALUE_INT" and m.name == EVENT_VALUE_NAME and m.get_srcSystem() == 1 \
                and m.get_srcComponent() == 1:
            self.events.append((int(m.value), int(m.time_boot_ms)))
        elif t == "MISSION_ITEM_REACHED":
            self.reached.append(m.seq)
        elif t == "HEARTBEAT" and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
            self.heartbeat = m
        elif t == "NAMED_VALUE_INT" and m.name == "FLIGHT_T0" and m.get_srcComponent() == 1 \
                and m.value != self.flight_t0_ms:
            self.flight_t0_ms, self.last_time_ms = m.value, 0
        elif t in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT") and m.get_srcSystem() == 1 \
                and m.get_srcComponent() == 1 and self.flight_t0_ms is not None:  # the vehicle's clock only
            self.last_time_ms = max(self.last_time_ms, m.time_boot_ms - self.flight_t0_ms)

    def recv(self, types: list[str] | None, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(blocking=True, timeout=min(left, 0.1))
            if m is None:
                continue
            self._note(m)
            if types is None or m.get_type() in types:
                return m

    def wait_for(self, pred: Any, timeout: float, what: str) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv(None, min(0.2, max(0.0, deadline - time.monotonic())))
            if m is not None and pred(m):
                return m
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def wait_vehicle(self, timeout: float = 10.0) -> None:
        self.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, timeout,
                      "the plant's heartbeat")

    def upload(self, items: list[MissionItem], timeout: float = 10.0) -> None:
        mav = self.conn.mav
        mav.mission_count_send(1, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
        deadline = time.monotonic() + timeout
        last_send = time.monotonic()
        while time.monotonic() < deadline:
            m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 0.5)
            if m is None:
                if time.monotonic() - last_send > 1.5:
                    mav.mission_count_send(1, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
                    last_send = time.monotonic()
                continue
            if m.get_type() == "MISSION_ACK":
                assert m.type == mavlink.MAV_MISSION_ACCEPTED, f"upload rejected: {m}"
                return
            it = items[m.seq]
            mav.mission_item_int_send(1, 1, it.seq, it.frame, it.command, 1 if it.seq == 0 else 0, it.autocontinue,
                                      it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                                      mavlink.MAV_MISSION_TYPE_MISSION)
            last_send = time.monotonic()
        raise AssertionError("mission upload timed out")

    def command(self, cmd: int, *params: float, timeout: float = 5.0) -> int:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        for _ in range(5):
            self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
            m = self.recv(["COMMAND_ACK"], timeout / 5)
            while m is not None and m.command != cmd:
                m = self.recv(["COMMAND_ACK"], timeout / 5)
            if m is not None:
                return int(m.result)
        raise AssertionError(f"no COMMAND_ACK for command {cmd}")

    def arm_and_start(self) -> None:
        assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        assert self.command(mavlink.MAV_CMD_MISSION_START, 0, 0) == mavlink.MAV_RESULT_ACCEPTED

    def force_disarm(self) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)

    def wait_mission_time(self, t_s: float, timeout: float, procs: list[Proc] | None = None) -> None:
        deadline = time.monotonic() + timeout
        while self.last_time_ms < t_s * 1000:
            if time.monotonic() > deadline:
                logs = "\n".join(p.log()[-3000:] for p in procs or [])
                raise AssertionError(f"mission time {self.last_time_ms / 1000} s < {t_s} s after {timeout} s\n{logs}")
            self.recv(None, 0.2)


class LinkProxy:
    """A loopback relay on the link between plant and companion (the plant's ``--companion`` points at ``port``):
    each plant datagram goes to :meth:`from_plant`, each companion datagram to :meth:`from_companion`, which forward
    them unchanged unless a subclass does otherwise. The receive loop is bounded (300 s) whatever the test does."""

    def __init__(self, companion_port: int) -> None:
        import threading

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.companion = ("127.0.0.1", companion_port)
        self.plant: tuple[str, int] | None = None
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def from_plant(self, data: bytes) -> None:
        self.sock.sendto(data, self.companion)

    def from_companion(self, data: bytes) -> None:
        if self.plant is not None:
            self.sock.sendto(data, self.plant)

    def _run(self) -> None:
        deadline = time.monotonic() + 300.0
        while not self.stop.is_set() and time.monotonic() < deadline:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            if addr == self.companion:
                self.from_companion(data)
            else:
                self.plant = addr
                self.from_plant(data)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        self.sock.close()


def read_plant_record(path: Path) -> tuple[list[str], np.ndarray, np.ndarray | None]:
    """(header, one row per period flown, the closing row or None). The plant ends its record with the state after
    the last period (no command: NaN in the w2_cmd columns). After a forced disarm in the air the record goes on
    with the fall, the motors cut (every w2_cmd exactly 0) until the ground: those periods are not flown by the
    companion (above the ground, unlike a landing's rows), and the first of them, the state at the disarm, is the
    closing row."""
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:] if ln])
    closing = None
    cmd = [header.index(f"w2_cmd_{i}") for i in range(1, 5)]
    if len(rows) and np.isnan(rows[-1, cmd[0]]):
        closing, rows = rows[-1], rows[:-1]
    cut = len(rows)
    z = header.index("z")
    while cut > 0 and (rows[cut - 1, cmd] == 0.0).all() and rows[cut - 1, z] > 0.0:  # landed rows (z = 0) stay
        cut -= 1
    if cut < len(rows):
        closing, rows = rows[cut], rows[:cut]
    if closing is not None:
        assert len(rows) == 0 or closing[0] == rows[-1, 0] + 4000
    assert not np.isnan(rows[:, header.index("w2_cmd_1")]).any()
    return header, rows, closing


def in_process_flight(n_steps: int, law: str = "cismc", source: str = "standard",
                      items: list[MissionItem] | None = None, fault: Any = None,
                      pid_preset: str = "per-degree") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The lockstep loop without sockets: state k -> measure -> controller -> float32 controls -> physics.

    Returns (states (n, 12) at the start of each period, commanded w^2 as the plant applies them (n, 4),
    controller outputs (n, 24), the state after the last period). The controls go through float32 exactly as
    HIL_ACTUATOR_CONTROLS carries them (written out here, independently of quadrotor.wire.motor_command_into).
    """
    from quadlaws.controller import O_W2, Controller, ControllerConfig
    from quadrotor.airframe import load_airframe
    from quadrotor.mission import schedule_from_items
    from quadrotor.physics import Vehicle
    from quadrotor.wire import measure

    home = Home()
    af = load_airframe("paper")
    sched = schedule_from_items(items or square_items(home), home)
    v = Vehicle(af) if fault is None else Vehicle(af, fault=fault)
    ctl = Controller(af, sched, ControllerConfig(law=law, pid_preset=pid_preset), dt=0.004)
    xs, w2s, outs = np.zeros((n_steps, 12)), np.zeros((n_steps, 4)), np.zeros((n_steps, 24))
    for k in range(n_steps):
        t = (k * 4000) / 1e6
        xs[k] = v.x
        out = ctl.update(t, measure(v.x, source, home))
        outs[k] = out
        w2 = np.array([float(np.float32(out[O_W2 + i] / af.w2_max)) * af.w2_max for i in range(4)])
        w2s[k] = w2
        v.step(w2)
    return xs, w2s, outs, v.x.copy()


def wait_log(proc: Proc, text: str, timeout: float, count: int = 1) -> None:
    deadline = time.monotonic() + timeout
    while proc.log().count(text) < count:
        if not proc.alive():
            raise AssertionError(f"{proc.name} exited ({proc.popen.returncode}) before {text!r}:\n{proc.log()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"{proc.name}: no {text!r} within {timeout} s:\n{proc.log()[-4000:]}")
        time.sleep(0.02)


@dataclass
class Flight:
    """A plant, a companion and a ground station on free loopback ports, the mission uploaded."""

    procs: Processes
    gcs: Gcs
    plant: Proc
    companion: Proc
    plant_record: Path
    companion_record: Path
    stats_path: Path
    companion_port: int
    gcs_port: int

    def start_mission(self) -> None:
        self.gcs.arm_and_start()

    def fly_until(self, t_s: float, timeout: float = 120.0) -> None:
        self.gcs.wait_mission_time(t_s, timeout, [self.plant, self.companion])

    def finish(self) -> None:
        """Disarm (forced, in the air) so the plant flushes its record, then stop both daemons by SIGTERM."""
        assert self.gcs.force_disarm() == mavlink.MAV_RESULT_ACCEPTED
        wait_log(self.companion, "event disarmed", 10.0)
        rc = self.companion.terminate()
        assert rc == 0, self.companion.log()
        self.plant.terminate()


def start_flight(procs: Processes, items: list[MissionItem] | None = None, companion_args: tuple[str, ...] = (),
                 plant_args: tuple[str, ...] = (), companion_port: int | None = None) -> Flight:
    tmp = procs.tmp
    gp = free_udp_port()
    cp = companion_port or free_udp_port()
    n = len(procs.procs)
    rec_p, rec_c, stats = tmp / f"plant-{n}.csv", tmp / f"companion-{n}.csv", tmp / f"stats-{n}.json"
    gcs = Gcs(gp)
    try:
        # A loaded machine can stall a process for seconds; the plant's companion-loss failsafe (wall clock) must
        # not end a flight whose point is something else (the failsafe test sets its own timeout).
        plant = procs.plant(gp, cp, rec_p, "--loss-timeout", "20", *plant_args)
        comp = procs.companion(cp, "--record", str(rec_c), "--stats", str(stats), *companion_args)
        gcs.wait_vehicle(60.0)
        wait_log(comp, "event connected", 60.0)
        gcs.upload(items or square_items())
        wait_log(comp, "event mission_downloaded", 15.0)
    except BaseException:
        gcs.close()
        raise
    return Flight(procs, gcs, plant, comp, rec_p, rec_c, stats, cp, gp)


class Subscriber:
    """A paho-mqtt client in its own thread that records every message on ``quadftc/#``, reconnecting by itself."""

    def __init__(self, port: int, ca: Path | None = None, username: str | None = None,
                 password: str | None = None) -> None:
        import threading

        import paho.mqtt.client as mqtt

        self.messages: list[tuple[float, str, bytes]] = []
        self.lock = threading.Lock()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"test-sub-{port}-{username}")
        if ca is not None:
            self.client.tls_set(ca_certs=str(ca))
        if username is not None:
            self.client.username_pw_set(username, password)
        self.subscribed = threading.Event()
        self.client.on_connect = lambda c, u, f, rc, p=None: c.subscribe("quadftc/#", qos=1)
        self.client.on_subscribe = lambda c, u, mid, rc, p=None: self.subscribed.set()
        self.client.on_message = self._on_message
        self.client.reconnect_delay_set(0.05, 0.5)
        self.client.connect("127.0.0.1", port, keepalive=5)
        self.client.loop_start()
        if not self.subscribed.wait(10.0):  # so no event published after this returns can be missed
            self.close()
            raise AssertionError(f"the test's MQTT subscriber could not subscribe on port {port} within 10 s")

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        with self.lock:
            self.messages.append((time.monotonic(), msg.topic, bytes(msg.payload)))

    def publish(self, topic: str, payload: str | bytes, wait_s: float = 0.0) -> None:
        """QoS 1; with ``wait_s``, until the broker's PUBACK (bounded): the broker has then handled it."""
        info = self.client.publish(topic, payload, qos=1)
        if wait_s > 0:
            info.wait_for_publish(wait_s)
            assert info.is_published(), f"no PUBACK within {wait_s} s"

    def of(self, suffix: str, since: float = 0.0) -> list[tuple[float, dict[str, Any]]]:
        import json

        with self.lock:
            got = [(t, p) for t, topic, p in self.messages if topic.endswith(suffix) and t >= since]
        return [(t, json.loads(p)) for t, p in got]

    def events(self, name: str) -> list[dict[str, Any]]:
        return [e for _, e in self.of("/events") if e.get("event") == name]

    def wait(self, pred: Any, timeout: float, what: str) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            v = pred()
            if v:
                return v
            time.sleep(0.02)
        raise AssertionError(f"MQTT: timed out after {timeout} s waiting for {what}")

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


def make_tls_files(tmp: Path) -> tuple[Path, Path, Path]:
    """A throw-away CA and a server certificate for 127.0.0.1 (openssl CLI), for a TLS broker in the tests."""
    ca_key, ca, key, csr, crt = (tmp / n for n in ("ca.key", "ca.pem", "server.key", "server.csr", "server.pem"))
    ext = tmp / "san.ext"
    ext.write_text("subjectAltName=IP:127.0.0.1\n")

    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(ca_key), "-out", str(ca), "-days", "2",
        "-subj", "/CN=quadftc test CA")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(csr), "-subj", "/CN=127.0.0.1")
    run("x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key), "-CAcreateserial", "-out", str(crt),
        "-days", "2", "-extfile", str(ext))
    return ca, crt, key


def start_tls_broker(procs: Processes, port: int, ca: Path, crt: Path, key: Path, passwd: Path | None) -> Proc:
    conf = procs.tmp / f"mosquitto-tls-{port}.conf"
    import getpass

    # run as ourselves: as root, Mosquitto would drop to user "mosquitto", who cannot read the test's files
    lines = [f"user {getpass.getuser()}", f"listener {port} 127.0.0.1", f"cafile {ca}", f"certfile {crt}",
             f"keyfile {key}", "persistence false"]
    lines += [f"password_file {passwd}", "allow_anonymous false"] if passwd else ["allow_anonymous true"]
    conf.write_text("\n".join(lines) + "\n")
    p = procs.start("mosquitto", [MOSQUITTO, "-c", str(conf)])
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        if p.popen.poll() is not None:
            raise RuntimeError(f"mosquitto (TLS) exited: {p.log()}")
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return p
        time.sleep(0.02)
    p.kill()
    raise RuntimeError(f"mosquitto (TLS) did not listen on {port} within 5 s: {p.log()}")
