"""The compose file, run unchanged: broker, plant, companion and ground fly the square, and everything goes again.

`docker compose up --exit-code-from ground` is what a user runs; its exit code is the ground runner's verdict
(0 completed, 1 crashed). The flight directory is read back from the `flights` volume and checked against the
in-process simulation of the same configuration (DESIGN.md: a lockstep flight and the in-process run line up),
the companion's MQTT telemetry is seen on the broker through its published loopback port, and `down --volumes`
leaves no container, network or volume of the project.

The flight itself has the marker ``compose_flight`` and is deselected by default (tests/docker/conftest.py) until
``quadftc fly`` exists; run it with ``-m compose_flight`` or ``QUADFTC_COMPOSE_FLIGHT=1``.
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
    docker,
    free_loopback_port,
    run,
)

pytestmark = pytest.mark.docker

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
    project = ComposeProject(name=f"qftctest{uuid.uuid4().hex[:10]}", env={}, mqtt_port=free_loopback_port(),
                             volumes_before=frozenset(docker("volume", "ls", "-q", timeout=30).stdout.split()))
    project.env = {**os.environ, **SCENARIO, "MQTT_PORT": str(project.mqtt_port), "MQTT_BIND": "127.0.0.1"}
    try:
        yield project
    finally:
        project("down", "--volumes", "--remove-orphans", "--timeout", "10", timeout=180, check=False)
    left = project.leftovers()
    assert not left, f"compose down left: {left}"


def _in_process_summary(tmp: Path) -> dict:
    """The same scenario through the in-process loop (quadftc simulate): the verdict the flight must give."""
    out = tmp / "in-process"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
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


@pytest.mark.compose_flight
def test_compose_flight_completes_reports_and_cleans_up(compose: ComposeProject, tmp_path: Path) -> None:
    compose("up", "-d", "--no-build", "broker", timeout=120)
    telemetry = MqttRecorder(compose.mqtt_port, "quadftc/#")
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
    assert list(flight.glob("*.tlog")), f"no .tlog in the flight directory: {sorted(p.name for p in flight.iterdir())}"
    assert list(flight.glob("*.csv")), "no CSV of the sampled states in the flight directory"

    expected = _in_process_summary(tmp_path)
    assert summary["completed"] == expected["completed"]
    assert summary["fault"] == expected["fault"]
    # Same configuration, same trajectory (lockstep): the tracking error agrees to well within a millimetre.
    assert summary["rms_position_error_m"] == pytest.approx(expected["rms_position_error_m"], abs=1e-3)

    topics = {topic for topic, _ in telemetry.messages}
    assert "quadftc/1/telemetry" in topics, f"no telemetry on the broker; topics seen: {sorted(topics)}"
    sample = next(json.loads(p) for t, p in telemetry.messages if t == "quadftc/1/telemetry")
    assert isinstance(sample, dict) and sample, sample
    print(f"compose flight: exit {up.returncode}, {flight_wall_s:.1f} s wall, "
          f"{sum(t == 'quadftc/1/telemetry' for t, _ in telemetry.messages)} telemetry messages")


def test_compose_services_find_each_other_and_down_removes_everything(compose: ComposeProject) -> None:
    """Without a flight: the plant reaches the companion by its service name, the companion reaches the broker by
    its name, the host sees the companion's events through the broker's published port; then `down --volumes`
    leaves nothing (the fixture asserts it)."""
    compose("up", "-d", "--no-build", "broker", timeout=120)
    events = MqttRecorder(compose.mqtt_port, "quadftc/+/events")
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
