"""The compose file, run unchanged: broker, plant, companion and ground fly the square, and everything goes again.

`docker compose up --exit-code-from ground` is what a user runs; its exit code is the ground runner's verdict
(0 completed, 1 crashed). The flight directory is read back from the `flights` volume and checked against the
in-process simulation of the same configuration (docs/design.md, "Clocks": a lockstep flight and the in-process run
line up), the companion's MQTT telemetry is seen on the broker through its published loopback port, and `down
--volumes` leaves no container, network or volume of the project.

Faults injected mid-flight (lockstep, so a flight the fault does not touch is the clean flight to the bit):
- the broker stopped and started: the flight is the clean one (bit for bit), and telemetry comes back;
- the companion stopped: the plant's companion-loss failsafe (COM_OF_LOSS_T, 1 s) ends the flight, the plant's
  STATUSTEXT is in its .tlog and the ground's summary names it;
- the companion restarted: the new companion reports the vehicle again on MQTT; the flight ends by the failsafe
  (a restart outlasts the 1 s loss timeout; answers after a failsafe are ignored until the next mission, as
  sitl_plant/failsafe.py documents), or completes if the restart was quicker than that.

Every test flying the stack has the marker ``compose_flight`` (deselect with ``-m "not compose_flight"``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from docker_harness import (
    COMPOSE_FILE,
    REPO,
    MqttRecorder,
    compose_command,
    connack,
    docker,
    run,
)

from support.ports import free_tcp_port

pytestmark = pytest.mark.docker

# A lockstep flight through the processes is bit-identical to `simulate` of the same scenario (README, docs/design.md):
# the same compiled kernels on the same MAVLink-rounded numbers. So every figure of the verdict agrees exactly.
VERDICT_KEYS = ("completed", "crash", "yaw_control_lost", "rms_position_error_m", "max_position_error_m",
                "max_tilt_deg", "final_position_error_m", "motor_saturation_fraction", "actuator_saturation_fraction",
                "flown_s", "duration_s", "fault")


def _assert_same_flight(summary: dict, expected: dict) -> None:
    differ = {k: (summary.get(k), expected.get(k)) for k in VERDICT_KEYS if summary.get(k) != expected.get(k)}
    assert not differ, f"the compose flight differs from quadftc simulate (flight, simulate): {differ}"
FLIGHT_TIMEOUT_S = 600.0  # a 60 s mission in lockstep through three containers takes far less; this is a bound
SCENARIO = {"CONTROLLER": "cismc", "FAULT_MOTOR": "1", "GAMMA": "0.15", "FAULT_TIME": "10", "AIRFRAME": "paper",
            "CLOCK": "lockstep", "FLIGHT": "flight"}


@dataclass
class ComposeProject:
    name: str
    env: dict[str, str]
    mqtt_port: int
    volumes_before: frozenset[str] = frozenset()

    def __call__(self, *args: str, timeout: float = 120.0, check: bool = True) -> subprocess.CompletedProcess[str]:
        return run([*compose_command(), "-f", str(COMPOSE_FILE), "-p", self.name, *args], timeout=timeout,
                   check=check, env=self.env)

    def _ids(self, kind: str, *extra: str) -> list[str]:
        base = {"container": ["ps", "-aq"], "network": ["network", "ls", "-q"], "volume": ["volume", "ls", "-q"]}
        out = docker(*base[kind], "--filter", f"label=com.docker.compose.project={self.name}", *extra, timeout=30)
        return out.stdout.split()

    def password(self, user: str) -> str:
        """A password the broker made at its start (docker/auth-init.sh): operator and viewer in its auth volume.
        Retried while the broker starts, bounded."""
        broker = self.container("broker")
        for _ in range(100):
            out = docker("exec", broker, "cat", f"/mosquitto/auth/{user}.pass", timeout=30, check=False)
            if out.returncode == 0 and out.stdout.strip():
                return out.stdout.strip()
            time.sleep(0.2)
        raise AssertionError(f"no {user} password in the broker after 20 s: {out.stderr}")

    def recorder(self, topic: str) -> MqttRecorder:
        """A host subscriber as the stack's viewer (the broker lets no anonymous client in)."""
        return MqttRecorder(self.mqtt_port, topic, username="viewer", password=self.password("viewer"))

    def container(self, service: str) -> str:
        ids = self._ids("container", "--filter", f"label=com.docker.compose.service={service}")
        assert len(ids) == 1, f"one {service} container expected, found {ids}"
        return ids[0]

    def leftovers(self) -> list[str]:
        """The project's containers, networks and volumes, and volumes that appeared since the start: the
        broker image's anonymous volumes carry no compose label."""
        labelled = [f"{kind} {i}" for kind in ("container", "network", "volume") for i in self._ids(kind)]
        new = sorted(set(docker("volume", "ls", "-q", timeout=30).stdout.split()) - self.volumes_before)
        return labelled + [f"volume {v}" for v in new if f"volume {v}" not in labelled]


@pytest.fixture
def compose(docker_images: None) -> Iterator[ComposeProject]:
    # Compose v1 keeps only [a-z0-9] of a project name; v2 also allows '-' and '_'. Use what both keep.
    project = ComposeProject(name=f"qftctest{uuid.uuid4().hex[:10]}", env={}, mqtt_port=free_tcp_port(),
                             volumes_before=frozenset(docker("volume", "ls", "-q", timeout=30).stdout.split()))
    project.env = {**os.environ, **SCENARIO, "MQTT_PORT": str(project.mqtt_port), "MQTT_BIND": "127.0.0.1"}
    try:
        yield project
    finally:
        project("down", "--volumes", "--remove-orphans", "--timeout", "10", timeout=180, check=False)
    left = project.leftovers()
    assert not left, f"compose down left: {left}"


@pytest.fixture(scope="module")
def in_process(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The same scenario through the in-process loop (quadftc simulate): the verdict the flight must give."""
    out = tmp_path_factory.mktemp("in-process")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = run([sys.executable, "-m", "quadftc", "simulate", "--controller", SCENARIO["CONTROLLER"],
                "--fault-motor", SCENARIO["FAULT_MOTOR"], "--gamma", SCENARIO["GAMMA"],
                "--fault-time", SCENARIO["FAULT_TIME"], "--airframe", SCENARIO["AIRFRAME"], "--json", "--no-plots",
                "--out", str(out)], timeout=300, env=env)
    return json.loads(proc.stdout)


def _copy_flight_dir(project: ComposeProject, dest: Path) -> Path:
    """The flight directory as the ground service left it in the `flights` volume (docker cp reads volumes)."""
    ground = project.container("ground")
    tar_path = dest / "flight.tar"
    with tar_path.open("wb") as f:
        proc = subprocess.run(["docker", "cp", f"{ground}:/flights/{SCENARIO['FLIGHT']}", "-"], stdout=f,
                              stderr=subprocess.PIPE, timeout=120, check=False)
    assert proc.returncode == 0, f"no flight directory in the volume: {proc.stderr.decode()}"
    with tarfile.open(tar_path) as tar:
        tar.extractall(dest, filter="data")
    return dest / SCENARIO["FLIGHT"]


def _tlog_frames(path: Path, msg_type: str) -> list[bytes]:
    """The raw frames of one message type in a .tlog (pymavlink's reader, bounded by the file)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    frames = []
    try:
        for _ in range(2_000_000):
            msg = log.recv_match(type=msg_type)
            if msg is None:
                break
            frames.append(bytes(msg.get_msgbuf()))
    finally:
        log.close()
    return frames


def _tlog_heartbeats(path: Path) -> int:
    """HEARTBEATs from the vehicle in a .tlog, read by pymavlink's own log reader (bounded by the file)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    count = 0
    try:
        for _ in range(2_000_000):
            msg = log.recv_match(type="HEARTBEAT")
            if msg is None:
                break
            count += msg.get_srcSystem() == 1
    finally:
        log.close()
    return count


@pytest.mark.compose_flight
def test_compose_flight_completes_reports_and_cleans_up(compose: ComposeProject, tmp_path: Path,
                                                        in_process: dict) -> None:
    compose("up", "-d", "--no-build", "broker", timeout=120)
    telemetry = compose.recorder("quadftc/#")
    telemetry.connect(timeout_s=30)
    try:
        t0 = time.monotonic()
        up = compose("up", "--no-build", "--exit-code-from", "ground", timeout=FLIGHT_TIMEOUT_S, check=False)
        flight_wall_s = time.monotonic() - t0
    finally:
        telemetry.close()
    logs = compose("logs", "--no-color", timeout=60, check=False).stdout
    assert up.returncode in (0, 1), f"the ground service could not fly (exit {up.returncode}):\n{logs[-4000:]}"

    flight = _copy_flight_dir(compose, tmp_path)
    summary = json.loads((flight / "summary.json").read_text())
    assert up.returncode == (0 if summary["completed"] else 1), (up.returncode, summary["completed"])
    names = sorted(str(p.relative_to(flight)) for p in flight.rglob("*"))
    assert "flight.csv" in names and "records/plant.tlog" in names, names
    assert _tlog_heartbeats(flight / "records" / "plant.tlog") > 0
    # the plant-companion link is signed by default (the key the auth service made): every answer the plant flew on
    answers = _tlog_frames(flight / "records" / "plant.tlog", "HIL_ACTUATOR_CONTROLS")
    assert answers and all(f[2] & 1 for f in answers), "an unsigned HIL_ACTUATOR_CONTROLS on the companion link"

    _assert_same_flight(summary, in_process)

    topics = {topic for topic, _ in telemetry.messages}
    assert "quadftc/1/telemetry" in topics, f"no telemetry on the broker; topics seen: {sorted(topics)}"
    sample = next(json.loads(p) for t, p in telemetry.messages if t == "quadftc/1/telemetry")
    assert isinstance(sample, dict) and sample, sample
    print(f"compose flight: exit {up.returncode}, {flight_wall_s:.1f} s wall, rms {summary['rms_position_error_m']!r}"
          f" vs in-process {in_process['rms_position_error_m']!r}, "
          f"{sum(t == 'quadftc/1/telemetry' for t, _ in telemetry.messages)} telemetry messages")


def test_compose_services_find_each_other_and_down_removes_everything(compose: ComposeProject) -> None:
    """Without a flight: the plant reaches the companion by its service name, the companion reaches the broker by
    its name, the host sees the companion's events through the broker's published port; then `down --volumes`
    leaves nothing (the fixture asserts it)."""
    compose("up", "-d", "--no-build", "broker", timeout=120)
    # the broker as compose runs it: no anonymous client, no wrong password; the viewer and operator made at start
    assert connack(compose.mqtt_port) == 135 and connack(compose.mqtt_port, "viewer", "guess") == 135
    assert connack(compose.mqtt_port, "operator", compose.password("operator")) == 0
    events = compose.recorder("quadftc/+/events")
    events.connect(timeout_s=30)
    try:
        compose("up", "-d", "--no-build", "companion", "plant", timeout=180)
        connected = events.wait_for("quadftc/1/events",
                                    lambda p: isinstance(p, dict) and p.get("event") == "connected", timeout_s=60)
    finally:
        events.close()
    assert connected is not None, (f"the companion never reported the plant's heartbeat; events: "
                                   f"{events.json_payloads('quadftc/1/events')[:5]}\n"
                                   f"{compose('logs', '--no-color', check=False).stdout[-3000:]}")
    assert connected.get("system") == 1 and connected.get("vehicle_type") == 2  # MAV_TYPE_QUADROTOR
    assert compose.leftovers(), "the project made no resources at all"


# ------------------------------------------------------------------------------------------------- faults
def _start_stack(compose: ComposeProject) -> MqttRecorder:
    """Broker first and a host subscriber on it, then the rest detached (a stopped broker or companion must not
    end the run as `up --exit-code-from` would)."""
    compose("up", "-d", "--no-build", "broker", timeout=120)
    rec = compose.recorder("quadftc/#")
    rec.connect(timeout_s=30)
    compose("up", "-d", "--no-build", timeout=180)
    return rec


def _wait_mission_time(compose: ComposeProject, rec: MqttRecorder, t_s: float) -> None:
    got = rec.wait_for("quadftc/1/telemetry", lambda p: isinstance(p, dict) and (p.get("t") or 0) > t_s,
                       timeout_s=120)
    assert got is not None, (f"no telemetry past mission time {t_s} s:\n"
                             f"{compose('logs', '--no-color', check=False).stdout[-3000:]}")


def _ground_exit(compose: ComposeProject) -> int:
    out = docker("wait", compose.container("ground"), timeout=FLIGHT_TIMEOUT_S).stdout.strip()
    return int(out)


def _statustexts(path: Path) -> list[str]:
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    texts = []
    try:
        for _ in range(2_000_000):
            msg = log.recv_match(type="STATUSTEXT")
            if msg is None:
                break
            if msg.get_srcSystem() == 1:
                texts.append(msg.text)
    finally:
        log.close()
    return texts


def _connected_events(rec: MqttRecorder) -> int:
    return sum(1 for p in rec.json_payloads("quadftc/1/events") if isinstance(p, dict) and p.get("event") ==
               "connected")


@pytest.mark.compose_flight
def test_broker_stopped_and_started_mid_flight_leaves_the_flight_unchanged(compose: ComposeProject,
                                                                          tmp_path: Path, in_process: dict) -> None:
    rec = _start_stack(compose)
    try:
        _wait_mission_time(compose, rec, 3.0)
        docker("stop", "-t", "2", compose.container("broker"), timeout=60)
        stopped_at = len(rec.messages)
        docker("start", compose.container("broker"), timeout=60)
        code = _ground_exit(compose)
        # The companion reconnects with backoff (at most 5 s); its telemetry comes back on the same broker.
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and len(rec.messages) <= stopped_at:
            rec.arrived.wait(0.2)
            rec.arrived.clear()
        back = len(rec.messages) > stopped_at
    finally:
        rec.close()
    summary = json.loads((_copy_flight_dir(compose, tmp_path) / "summary.json").read_text())
    assert code == 0 and summary["completed"], (code, summary.get("end"))
    _assert_same_flight(summary, in_process)
    assert back, "no MQTT message from the companion after the broker came back"
    print(f"broker stopped and started: ground exit {code}, rms {summary['rms_position_error_m']!r}")


@pytest.mark.compose_flight
def test_companion_stopped_mid_flight_triggers_the_plants_failsafe(compose: ComposeProject, tmp_path: Path) -> None:
    rec = _start_stack(compose)
    try:
        _wait_mission_time(compose, rec, 3.0)
        docker("stop", "-t", "5", compose.container("companion"), timeout=60)
        code = _ground_exit(compose)
    finally:
        rec.close()
    flight = _copy_flight_dir(compose, tmp_path)
    summary = json.loads((flight / "summary.json").read_text())
    texts = _statustexts(flight / "records" / "plant.tlog")
    assert any(t.startswith("failsafe: companion lost") for t in texts), texts
    assert not summary["completed"]
    assert "failsafe" in (summary.get("end") or ""), summary.get("end")
    assert code != 0, "a flight ended by a failsafe must not report success"
    print(f"companion stopped: ground exit {code}, end: {summary.get('end')}")


@pytest.mark.compose_flight
def test_companion_restarted_mid_flight_reconnects(compose: ComposeProject, tmp_path: Path,
                                                   in_process: dict) -> None:
    rec = _start_stack(compose)
    try:
        _wait_mission_time(compose, rec, 3.0)
        before = _connected_events(rec)
        docker("restart", "-t", "5", compose.container("companion"), timeout=60)
        code = _ground_exit(compose)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and _connected_events(rec) <= before:
            rec.arrived.wait(0.2)
            rec.arrived.clear()
        after = _connected_events(rec)
    finally:
        rec.close()
    assert before >= 1 and after > before, "the restarted companion did not report the vehicle on MQTT"
    flight = _copy_flight_dir(compose, tmp_path)
    summary = json.loads((flight / "summary.json").read_text())
    texts = _statustexts(flight / "records" / "plant.tlog")
    failsafe = any(t.startswith("failsafe: companion lost") for t in texts)
    print(f"companion restarted: ground exit {code}, failsafe {failsafe}, end: {summary.get('end')}")
    if failsafe:
        assert not summary["completed"] and "failsafe" in (summary.get("end") or ""), summary.get("end")
        assert code != 0
    else:
        # The restart beat COM_OF_LOSS_T and the flight went on. The new companion process has none of the old one's
        # controller state (integrators, filter), so it takes over from zero at t > 0: the same scenario, not the
        # same bits (seen: RMS 0.0190 m against the clean 0.0200 m). It must still fly the square as well.
        assert code == 0 and summary["completed"], (code, summary.get("end"))
        for k in ("completed", "crash", "flown_s", "duration_s", "fault"):
            assert summary.get(k) == in_process.get(k), (k, summary.get(k), in_process.get(k))
        assert summary["rms_position_error_m"] <= 1.5 * in_process["rms_position_error_m"]
        assert summary["max_position_error_m"] <= 1.5 * in_process["max_position_error_m"]
