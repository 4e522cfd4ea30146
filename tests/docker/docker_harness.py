"""Running Docker from tests: commands with timeouts, and every resource a test makes, found again and removed.

Each test labels what it creates (``org.quadftc.test=<run id>``), so the cleanup finds exactly its own containers
and networks; anonymous volumes (the broker image declares two) carry no label, so the volumes that appeared
during the test are compared with a snapshot taken at its start.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import paho.mqtt.client as mqtt

REPO = Path(__file__).resolve().parents[2]
ENGINE_SCRIPT = REPO / "scripts" / "docker-engine"
BUILD_SCRIPT = REPO / "scripts" / "build-images"
COMPOSE_FILE = REPO / "docker" / "docker-compose.yml"
MOSQUITTO_CONF = REPO / "docker" / "mosquitto.conf"
MOSQUITTO_ACL = REPO / "docker" / "mosquitto.acl"
AUTH_INIT = REPO / "docker" / "auth-init.sh"
PROJECT_IMAGE = "quadftc:local"
BROKER_IMAGE = "eclipse-mosquitto:2"
LABEL = "org.quadftc.test"


class CommandError(AssertionError):
    pass


def _tail(text: str, lines: int = 40) -> str:
    return "\n".join(text.splitlines()[-lines:])


def run(cmd: Sequence[str], *, timeout: float, check: bool = True, env: dict[str, str] | None = None,
        cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``cmd`` to completion within ``timeout`` seconds; with ``check``, a non-zero exit is a test failure."""
    try:
        proc = subprocess.run(list(cmd), capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd,
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as e:
        out = e.stdout.decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        err = e.stderr.decode() if isinstance(e.stderr, bytes) else (e.stderr or "")
        raise CommandError(f"{' '.join(cmd)}: no exit within {timeout:g} s\nstdout:\n{_tail(out)}\n"
                            f"stderr:\n{_tail(err)}") from None
    if check and proc.returncode != 0:
        raise CommandError(f"{' '.join(cmd)}: exit {proc.returncode}\nstdout:\n{_tail(proc.stdout)}\n"
                            f"stderr:\n{_tail(proc.stderr)}")
    return proc


def docker(*args: str, timeout: float = 60.0, check: bool = True) -> subprocess.CompletedProcess[str]:
    return run(["docker", *args], timeout=timeout, check=check)


def engine_answers() -> bool:
    if shutil.which("docker") is None:
        return False
    try:
        return run(["docker", "info"], timeout=15, check=False).returncode == 0
    except CommandError:
        return False


def compose_command() -> list[str]:
    """Compose v2 (``docker compose``) where the CLI has it, else Debian 12's ``docker-compose`` 1.29."""
    if run(["docker", "compose", "version"], timeout=15, check=False).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    raise CommandError("neither `docker compose` nor `docker-compose` is installed; run scripts/docker-engine")


def _ids(*args: str) -> list[str]:
    return [x for x in docker(*args, timeout=30).stdout.split() if x]


@dataclass
class Resources:
    """What one test made in the engine; :meth:`cleanup` removes it all and returns what would not go."""

    run_id: str = field(default_factory=lambda: uuid.uuid4().hex[:10])
    volumes_before: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.volumes_before = set(_ids("volume", "ls", "-q"))

    @property
    def label(self) -> str:
        return f"{LABEL}={self.run_id}"

    def name(self, what: str) -> str:
        return f"quadftc-test-{self.run_id}-{what}"

    def containers(self) -> list[str]:
        return _ids("ps", "-aq", "--filter", f"label={self.label}")

    def networks(self) -> list[str]:
        return _ids("network", "ls", "-q", "--filter", f"label={self.label}")

    def new_volumes(self) -> list[str]:
        return sorted(set(_ids("volume", "ls", "-q")) - self.volumes_before)

    def cleanup(self) -> list[str]:
        for cid in self.containers():
            docker("rm", "-f", "-v", cid, timeout=60, check=False)
        for nid in self.networks():
            docker("network", "rm", nid, timeout=30, check=False)
        for vol in self.new_volumes():
            docker("volume", "rm", "-f", vol, timeout=30, check=False)
        return ([f"container {c}" for c in self.containers()] + [f"network {n}" for n in self.networks()]
                + [f"volume {v}" for v in self.new_volumes()])


class MqttRecorder:
    """A paho client on the host that records what arrives on one topic filter (through a published port)."""

    def __init__(self, port: int, topic: str, username: str | None = None, password: str | None = None) -> None:
        self.messages: list[tuple[str, bytes]] = []
        self.subscribed = threading.Event()
        self.arrived = threading.Event()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"quadftc-test-{uuid.uuid4().hex[:8]}")
        if username is not None:
            self.client.username_pw_set(username, password)
        self.client.on_connect = lambda c, *_: c.subscribe(topic, qos=1)
        self.client.on_subscribe = lambda *_: self.subscribed.set()
        self.client.on_message = self._on_message
        self.port = port

    def _on_message(self, _c: mqtt.Client, _u: object, msg: mqtt.MQTTMessage) -> None:
        self.messages.append((msg.topic, msg.payload))
        self.arrived.set()

    def connect(self, timeout_s: float) -> None:
        """Connect, retrying while the broker container starts, within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        for _ in range(int(timeout_s / 0.2) + 1):
            try:
                self.client.connect("127.0.0.1", self.port, keepalive=10)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.client.loop_start()
        assert self.subscribed.wait(timeout_s), f"no SUBACK from the broker on 127.0.0.1:{self.port}"

    def json_payloads(self, topic: str) -> list[object]:
        out = []
        for t, payload in list(self.messages):
            if t == topic:
                try:
                    out.append(json.loads(payload))
                except ValueError:
                    out.append(None)
        return out

    def wait_for(self, topic: str, predicate: Callable[[object], bool], timeout_s: float) -> object | None:
        """The first JSON payload on ``topic`` that satisfies ``predicate``, waiting at most ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        for _ in range(int(timeout_s / 0.1) + 1):
            for p in self.json_payloads(topic):
                if predicate(p):
                    return p
            if time.monotonic() > deadline:
                break
            self.arrived.wait(0.1)
            self.arrived.clear()
        return None

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


def connack(port: int, username: str | None = None, password: str | None = None, timeout_s: float = 20.0) -> int:
    """The CONNACK reason code a host client gets from the broker on ``port`` (0 accepted, 135 not authorised)."""
    got: list[int] = []
    done = threading.Event()
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"quadftc-probe-{uuid.uuid4().hex[:8]}")
    if username is not None:
        c.username_pw_set(username, password)

    def on_connect(_c: mqtt.Client, _u: object, _f: object, rc: object, _p: object = None) -> None:
        got.append(int(getattr(rc, "value", rc)))  # type: ignore[call-overload]
        done.set()

    c.on_connect = on_connect
    c.connect("127.0.0.1", port, keepalive=10)
    c.loop_start()
    try:
        assert done.wait(timeout_s), f"no CONNACK from 127.0.0.1:{port} within {timeout_s} s"
    finally:
        c.loop_stop()
        c.disconnect()
    return got[0]
