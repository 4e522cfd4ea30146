"""Interoperability with MAVProxy itself, headless, commands fed on stdin: it sees a quadrotor, loads and lists
the square, and sets the fault parameter at run time; stock MAVProxy has the parameters over FTP at once, and lists,
downloads and cannot delete the vehicle's files."""

from __future__ import annotations

import math
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from plant_harness import START_TIMEOUT_S, Peer, mavlink

from quadrotor.geodetic import Home
from sitl_plant.params import Params
from support.ports import free_udp_port
from support.processes import REPO, child_env, stop_process

pytestmark = pytest.mark.processes
M = mavlink
SQUARE = REPO / "missions" / "square.waypoints"


class MavProxy:
    def __init__(self, master_port: int, basedir: Path, modules: str | None = "wp,param,cmdlong,mode,arm",
                 master: str | None = None) -> None:
        """``modules=None``: MAVProxy's own default module set, as a user starts it; ``master``: another
        connection than listening on ``master_port``."""
        exe = Path(sys.executable).with_name("mavproxy.py")
        self.proc = subprocess.Popen(
            [sys.executable, str(exe), f"--master={master or f'udpin:127.0.0.1:{master_port}'}",
             f"--state-basedir={basedir}",
             *([f"--default-modules={modules}"] if modules is not None else [])],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=child_env(),
            cwd=basedir)
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        self.out: list[str] = []
        self.matched_at = 0.0  # when the line wait_for last matched was read (time.monotonic)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put((time.monotonic(), line.rstrip("\n")))

    def cmd(self, text: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def mark(self) -> int:
        """A place in the output: ``wait_for(..., since=mark)`` looks at every line printed after it, so the order in
        which MAVProxy prints (an ACK, a mode change, mission progress) does not matter."""
        while True:
            try:
                self.out.append(self.lines.get_nowait()[1])
            except queue.Empty:
                return len(self.out)

    def wait_for(self, pattern: str, timeout: float = 15.0, since: int | None = None) -> re.Match[str]:
        """The next output line matching ``pattern``, or with ``since`` the first such line printed after that
        mark (0: any line so far)."""
        end = time.monotonic() + timeout
        rx = re.compile(pattern)
        if since is not None:
            for line in self.out[since:]:
                if m := rx.search(line):
                    return m
        while (left := end - time.monotonic()) > 0:
            try:
                at, line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.out.append(line)
            m = rx.search(line)
            if m:
                self.matched_at = at
                return m
        raise AssertionError(f"MAVProxy did not print {pattern!r} within {timeout} s; output:\n" + "\n".join(self.out))

    def command(self, text: str, *patterns: str, timeout: float = 15.0) -> list[re.Match[str]]:
        """Type ``text``, then wait for each pattern among the lines printed since, in any order."""
        k = self.mark()
        self.cmd(text)
        return [self.wait_for(p, timeout, since=k) for p in patterns]

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.cmd("exit")
                self.proc.wait(10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(5)


def _waypoints(path: Path) -> list[list[str]]:
    return [line.split("\t") for line in path.read_text().splitlines()[1:] if line.strip()]


def test_mavproxy_loads_lists_and_sets_fault(start_plant, tmp_path):
    assert SQUARE.exists(), "missions/square.waypoints is part of the repository"
    mp_port, listen = free_udp_port(), free_udp_port()
    p = start_plant("--fault-motor", "1", "--gamma", "0.15", "--gcs", f"udpout:127.0.0.1:{mp_port}",
                    "--gcs-listen", f"udpin:127.0.0.1:{listen}", wait=False)
    watcher = Peer(sysid=252)
    p.peers.append(watcher)
    mp = MavProxy(mp_port, tmp_path)
    try:
        mp.wait_for(r"Detected vehicle 1:1", START_TIMEOUT_S)
        watcher.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
                     ("127.0.0.1", listen))
        # the vehicle's own (MAVProxy's HEARTBEAT reaches this second ground station too, routed by the plant)
        assert watcher.expect("HEARTBEAT", 5.0, cond=lambda m: m.get_srcComponent() == 1).type == M.MAV_TYPE_QUADROTOR
        mp.cmd(f"wp load {SQUARE}")
        mp.wait_for(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
        mp.cmd("wp list")
        rows = [mp.wait_for(r"^(\d+) (\d+) ([-\d.]+) ([-\d.]+) ([-\d.]+) p1=([-\d.]+)") for _ in range(5)]
        mp.wait_for(r"Saved 5 waypoints")
        for got, want in zip(rows, _waypoints(SQUARE), strict=True):
            cmd, frame, lat, lon, alt, hold = got.groups()
            assert (int(cmd), int(frame)) == (int(want[3]), int(want[2]))
            assert float(lat) == pytest.approx(float(want[8]), abs=1e-7)
            assert float(lon) == pytest.approx(float(want[9]), abs=1e-7)
            assert float(alt) == pytest.approx(float(want[10]))
            assert float(hold) == pytest.approx(float(want[4]))
        mp.wait_for(rf"Received {len(Params.names())} parameters", 30.0, since=0)  # its own download
        mp.cmd("param set SIM_FAULT_GAMMA 0.3")
        pv = watcher.expect("PARAM_VALUE", 10.0, cond=lambda m: m.param_id == "SIM_FAULT_GAMMA")
        assert pv.param_value == pytest.approx(0.3, abs=1e-7)
        mp.cmd("param show SIM_FAULT_GAMMA")
        assert float(mp.wait_for(r"SIM_FAULT_GAMMA\s+([-\d.]+)").group(1)) == pytest.approx(0.3, abs=1e-7)
    finally:
        mp.close()
    assert p.stop() == 0
    assert "mission: 5 items accepted" in p.log()


def test_stock_mavproxy_has_the_parameters_over_ftp_at_once(start_plant, tmp_path):
    """MAVProxy asks for @PARAM/param.pck over FTP first; unanswered, it waited 11-13 s for its FTP timeout before
    falling back to PARAM_REQUEST_LIST. Served, the parameters are there as soon as its 1 Hz parameter check asks."""
    mp_port, listen = free_udp_port(), free_udp_port()
    tlog = tmp_path / "plant.tlog"
    p = start_plant("--fault-motor", "1", "--gamma", "0.15", "--gcs", f"udpout:127.0.0.1:{mp_port}",
                    "--gcs-listen", f"udpin:127.0.0.1:{listen}", "--tlog", str(tlog), wait=False)
    watcher = Peer(sysid=252)
    p.peers.append(watcher)
    mp = MavProxy(mp_port, tmp_path, modules=None)
    try:
        mp.wait_for(r"Detected vehicle 1:1", START_TIMEOUT_S)
        # "(ftp)": the parameters came over FTP, not from the PARAM_REQUEST_LIST fallback after MAVProxy's FTP
        # timeout; the 10 s bound (under that timeout) only keeps the wait finite
        n_params = int(mp.wait_for(r"Received (\d+) parameters \(ftp\)", 10.0).group(1))
        assert n_params == len(Params.names())
        watcher.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
                     ("127.0.0.1", listen))
        mp.cmd("param set SIM_FAULT_GAMMA 0.3")
        pv = watcher.expect("PARAM_VALUE", 10.0, cond=lambda m: m.param_id == "SIM_FAULT_GAMMA")
        assert pv.param_value == pytest.approx(0.3, abs=1e-7)
        mp.cmd("param show SIM_FAULT_MOT")
        assert float(mp.wait_for(r"SIM_FAULT_MOT\s+([-\d.]+)").group(1)) == 1.0  # the value from --fault-motor

        mp.cmd("ftp list /")
        mp.wait_for(r"^\s*D @PARAM$")
        size = int(mp.wait_for(r"^\s+plant\.tlog\t(\d+)").group(1))
        mp.wait_for(r"Total size")
        assert size > 0
        mp.cmd("ftp set burst_read_size 40")  # 40-byte blocks, 64 a burst: the download takes several bursts
        mp.cmd("ftp get plant.tlog got.tlog")
        n = int(mp.wait_for(r"Wrote (\d+) bytes to got\.tlog", 20.0).group(1))
        local = tmp_path / "got.tlog"
        end = time.monotonic() + 5.0  # MAVProxy closes the local file when it drops the transfer, after the print
        while local.stat().st_size < n and time.monotonic() < end:
            time.sleep(0.02)
        got = local.read_bytes()
        assert len(got) == n >= size > 2 * 64 * 40
        assert tlog.read_bytes()[:n] == got  # the file as it was at open; the plant has gone on writing since
        mp.cmd("ftp crc plant.tlog")
        mp.wait_for(r"crc: plant\.tlog 0x[0-9a-f]{8}")
        mp.cmd("ftp rm plant.tlog")
        mp.wait_for(r"Remove failed .*opcode:129 .*\[9\]")  # NAK FileProtected: the tree is read-only
        assert tlog.exists()
    finally:
        mp.close()
    assert p.stop() == 0
    assert not [line for line in mp.out if "FTP: request timed out" in line or "ftp open failed" in line]


def test_stock_mavproxy_flies_the_px4_way(start_plant, tmp_path):
    """docs/ground-stations.md's MAVProxy steps with the companion flying: upload, arm, PX4 Mission mode, Hold,
    Mission (resume), Land (lands, disarms); a second mission started by arming in Mission mode, Hold, home set where
    the vehicle holds, RTL to that home; failure injection on one motor and on all; no "fence breach" and no "Time has
    wrapped" (the ground's time stamps run on from boot across the missions) at any point. The PX4 modes by `long
    DO_SET_MODE 1 4 <sub mode>`: MAVProxy's own `mode MISSION` cannot set a PX4 mode (it hands pymavlink's (base,
    main, sub) tuple on as one number: "required argument is not a float")."""
    mp_port, comp_port = free_udp_port(), free_udp_port()
    with open(tmp_path / "companion.log", "wb") as log:
        companion = subprocess.Popen([sys.executable, "-m", "companion", "--connect", f"udpin:127.0.0.1:{comp_port}"],
                                     stdout=log, stderr=subprocess.STDOUT, env=child_env(), cwd=tmp_path)
    p = start_plant("--gcs", f"udpout:127.0.0.1:{mp_port}", "--companion", f"udpout:127.0.0.1:{comp_port}",
                    wait=False)
    mp = MavProxy(mp_port, tmp_path, modules=None)
    mode_ok = r"COMMAND_ACK: DO_SET_MODE: ACCEPTED"  # printed at once, whatever the mission prints around it
    home_rx = r"HOME_POSITION \{latitude : (-?\d+), longitude : (-?\d+), altitude : (-?\d+)"
    gpi_rx = (r"GLOBAL_POSITION_INT \{time_boot_ms : \d+, lat : (-?\d+), lon : (-?\d+), alt : -?\d+, "
              r"relative_alt : (-?\d+)")
    try:
        mp.wait_for(r"Detected vehicle 1:1", 60.0)
        mp.wait_for(r"Received \d+ parameters \(ftp\)", 10.0)
        # the companion (the onboard computer, 1:191, its heartbeat routed by the vehicle) is up before the flight:
        # it may take seconds to load its compiled kernels, and a mission with nobody flying it fails safe at once
        mp.wait_for(r"Detected vehicle 1:191", 60.0, since=0)
        mp.command(f"wp load {SQUARE}", r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
        mp.command("arm throttle", r"\bARMED\b", timeout=10.0)
        mp.command("long DO_SET_MODE 1 4 4", mode_ok, r"waypoint 2", timeout=60.0)  # AUTO.MISSION
        mp.command("long DO_SET_MODE 1 4 3", mode_ok, timeout=10.0)  # AUTO.LOITER: Hold
        # resume; 30 s of mission time and more: a clock restarted at the next mission would wrap
        mp.command("long DO_SET_MODE 1 4 4", mode_ok, r"waypoint 4", timeout=60.0)
        mp.command("long DO_SET_MODE 1 4 6", mode_ok, r"DISARMED", timeout=60.0)  # AUTO.LAND: lands, disarms
        # PX4: Mission mode selected on the ground, then arming starts the mission
        mp.command("long DO_SET_MODE 1 4 4", mode_ok, timeout=10.0)
        mp.command("arm throttle", r"\bARMED\b", r"waypoint 2", timeout=60.0)
        # Hold somewhere past item 1 (1.5 m east of the origin, 2 m up), home set where it holds (sent to the ground
        # at once), then RTL flies there and lands
        mp.command("long DO_SET_MODE 1 4 3", mode_ok, timeout=10.0)
        held = mp.command("status GLOBAL_POSITION_INT", gpi_rx, timeout=10.0)[0]
        lat_p, lon_p, rel_p = (int(v) for v in held.groups())
        mp.command("long DO_SET_HOME 1", r"COMMAND_ACK: DO_SET_HOME: ACCEPTED", timeout=10.0)
        lat_h, lon_h, alt_h = (int(v) for v in mp.command("status HOME_POSITION", home_rx, timeout=10.0)[0].groups())
        mp.command("long DO_SET_MODE 1 4 5", mode_ok, r"DISARMED", timeout=60.0)  # AUTO.RTL: home, landed
        lat, lon, rel = (int(v) for v in mp.command("status GLOBAL_POSITION_INT", gpi_rx, timeout=10.0)[0].groups())
        mp.command("param set SYS_FAILURE_EN 1")
        for _ in range(10):  # MAVProxy sends queued PARAM_SETs from its idle loop: read it back before going on
            if mp.command("param fetch SYS_FAILURE_EN", r"SYS_FAILURE_EN = (\d+)", timeout=10.0)[0].group(1) == "1":
                break
        ack = r"COMMAND_ACK: INJECT_FAILURE: (\w+)"
        inject = mp.command("long INJECT_FAILURE 101 1 1", ack, timeout=10.0)[0].group(1)  # SYSTEM_MOTOR, OFF, motor 1
        clear = mp.command("long INJECT_FAILURE 101 0 1", ack, timeout=10.0)[0].group(1)  # OK: cleared
        inject_all = mp.command("long INJECT_FAILURE 101 1 0", ack, timeout=10.0)[0].group(1)  # instance 0: all
        clear_all = mp.command("long INJECT_FAILURE 101 0 0", ack, timeout=10.0)[0].group(1)
    finally:
        mp.close()
        stop_process(companion)
    assert p.stop() == 0
    while not mp.lines.empty():
        mp.out.append(mp.lines.get()[1])
    text = "\n".join(mp.out)
    origin = Home()
    problems = [what for what, bad in (
        ("MAVProxy printed 'fence breach'", "fence breach" in text),
        ("MAVProxy printed 'Time has wrapped'", "Time has wrapped" in text),
        # 1e-7 degrees: 1.1 cm north, 0.75 cm east here; 0.3 m is the drift of a Hold just entered at 0.15 m/s
        (f"home {lat_h}, {lon_h}, {alt_h} is not where the vehicle held ({lat_p}, {lon_p}, {rel_p} mm up)",
         abs(lat_h - lat_p) > 27 or abs(lon_h - lon_p) > 40
         or abs(alt_h - round(origin.alt_m * 1000) - rel_p) > 300 or rel_p < 1500),
        (f"the vehicle held at {lat_p}, {lon_p}, under 1 m from the origin: home did not move",
         math.hypot((lat_p - round(origin.lat_deg * 1e7)) * 1.1, (lon_p - round(origin.lon_deg * 1e7)) * 0.75) < 100),
        (f"landed at {lat}, {lon}, {rel} mm above home, not below the home at {lat_h}, {lon_h}",
         abs(lat - lat_h) > 30 or abs(lon - lon_h) > 40 or abs(rel + (alt_h - round(origin.alt_m * 1000))) > 150),
        (f"INJECT_FAILURE motor 1 OFF: {inject}", inject != "ACCEPTED"),
        (f"INJECT_FAILURE motor 1 OK: {clear}", clear != "ACCEPTED"),
        (f"INJECT_FAILURE all motors OFF: {inject_all}", inject_all != "ACCEPTED"),
        (f"INJECT_FAILURE all motors OK: {clear_all}", clear_all != "ACCEPTED"))
        if bad]
    assert not problems, "; ".join(problems) + "\n" + text
