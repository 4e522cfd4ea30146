"""Test harness for process-level flights: the plant and companion as real processes, Mosquitto brokers (plain and
TLS), and a flight of the two with a ground station on free loopback ports, the mission uploaded."""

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

from companion_gcs import Gcs
from pymavlink.dialects.v20 import common as mavlink

from quadrotor.geodetic import Home
from quadrotor.mission import MissionItem, items_from_points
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


# The benchmarks (benchmarks/bench_soak*.py, bench_companion_loop.py) take these from here too.
from flight_records import in_process_flight, read_plant_record  # noqa: E402
from mqtt_subscriber import Subscriber  # noqa: E402

from support.ports import free_tcp_port  # noqa: E402

__all__ = ["REPO", "SQUARE_POINTS", "Processes", "Subscriber", "child_env", "free_tcp_port", "free_udp_port",
           "in_process_flight", "read_plant_record", "square_items", "start_flight", "wait_log"]
