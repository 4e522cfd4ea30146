"""The new protocol paths under attack during a flight (issue 26, item 4): while ``quadftc fly --connect`` flies the
square in lockstep through a plant and a companion started by hand, a seeded, bounded burst of hostile frames
(tests/fuzz_protocols.py: set-points of all three kinds, MANUAL_CONTROL, fence and rally uploads that cannot
complete, log-download requests, FTP requests, and the orders a hostile peer wants with their CRC broken) hits the
plant's three ports and the companion's, from the vehicle's own ids, the companion's and strangers'. Both daemons
stay up; the parameters, the mission, the fence and the rally points read back as before; and the flight is
``quadftc simulate``'s, bit for bit.

Nothing here depends on the plant lacking offboard, fence/rally or log download: every frame is one a correct
autopilot does not act on (no mode change to offboard is sent; no upload can complete; erase and FTP writes go to
other systems only), and the snapshots compare whatever the plant answers after with what it answered before.
"""

from __future__ import annotations

import os
import random
import re
import socket
import sys
import threading
import time
from pathlib import Path

import pytest
from ground_stack import compare_with_simulate, plant_by_hand, wait_log

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fuzz_protocols import SNAPSHOT_ID, harmless, hostile_frames, parsed

pytestmark = pytest.mark.processes
M = mavlink
N_PER_PORT = 500
SEED = 20261222
AUTO_MISSION = (4 << 16) | (4 << 24)  # PX4 custom mode AUTO.MISSION
ARGV = ["--duration", "20"]
MISSION_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)


class Ground:
    """The plant's primary ground link (its ``--gcs`` target): a socket that reads the plant's stream, takes
    snapshots of what an invalid frame must not change as ground station (250, 190), and runs the hostile burst
    in a thread once the mission flies."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", port))
        self.mav = M.MAVLink(None, *SNAPSHOT_ID)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.plant: tuple[str, int] | None = None
        self.in_mission = False
        self.sent = 0
        self.finished_at = float("inf")
        self.mission_at_start: object = None
        self.done = threading.Event()
        self.thread: threading.Thread | None = None

    # -- reading ---------------------------------------------------------------------------------------------
    def recv(self, timeout: float) -> list:
        self.sock.settimeout(max(1e-3, timeout))
        try:
            data, self.plant = self.sock.recvfrom(65536)
        except TimeoutError:
            return []
        msgs = [m for m in self.parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        for m in msgs:
            if (m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
                    and m.custom_mode == AUTO_MISSION):
                self.in_mission = True
        return msgs

    def expect(self, pred, timeout: float):
        """The first message from the vehicle (1, 1) addressed to us that ``pred`` accepts, or None."""
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            for m in self.recv(min(left, 0.2)):
                if m.get_srcSystem() != 1 or m.get_srcComponent() != 1:
                    continue
                to = (getattr(m, "target_system", SNAPSHOT_ID[0]), getattr(m, "target_component", SNAPSHOT_ID[1]))
                if to == SNAPSHOT_ID and pred(m):
                    return m
        return None

    def send(self, msg) -> None:
        assert self.plant is not None, "no datagram from the plant yet"
        self.sock.sendto(bytes(msg.pack(self.mav)), self.plant)
        self.mav.seq = (self.mav.seq + 1) & 0xFF

    # -- snapshots -------------------------------------------------------------------------------------------
    def params(self) -> dict[str, tuple[float, int]]:
        got: dict[str, tuple[float, int]] = {}
        total = None
        for _ in range(3):
            self.send(M.MAVLink_param_request_list_message(1, 1))
            while total is None or len(got) < total:
                m = self.expect(lambda m: m.get_type() == "PARAM_VALUE", 3.0)
                if m is None:
                    break
                total = m.param_count
                got[m.param_id] = (m.param_value, m.param_type)
            if total is not None and len(got) == total:
                return got
        raise AssertionError(f"parameter list incomplete: {len(got)} of {total}")

    def mission(self, mission_type: int) -> tuple:
        """("items", every item's fields) or ("ack", result): whatever the plant answers a download of that type
        (an autopilot without fences answers with an ACK, one with them with a count, maybe 0)."""
        def of_type(name: str):
            return lambda m: m.get_type() == name and m.mission_type == mission_type

        for _ in range(3):
            self.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
            m = self.expect(lambda m: of_type("MISSION_COUNT")(m) or of_type("MISSION_ACK")(m), 3.0)
            if m is None:
                continue
            if m.get_type() == "MISSION_ACK":
                return "ack", m.type
            items = []
            for seq in range(m.count):
                for _ in range(3):
                    self.send(M.MAVLink_mission_request_int_message(1, 1, seq, mission_type))
                    it = self.expect(lambda i, s=seq: of_type("MISSION_ITEM_INT")(i) and i.seq == s, 2.0)
                    if it is not None:
                        break
                assert it is not None, f"item {seq} of mission type {mission_type} not sent"
                items.append((it.seq, it.frame, it.command, it.param1, it.param2, it.param3, it.param4, it.x, it.y,
                              it.z, it.autocontinue))
            self.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, mission_type))
            return "items", tuple(items)
        raise AssertionError(f"no answer to a download of mission type {mission_type}")

    def snapshot(self) -> dict:
        return {"params": self.params(), **{f"mission_type_{t}": self.mission(t) for t in MISSION_TYPES}}

    def drain(self, quiet_s: float = 0.5, limit_s: float = 20.0) -> None:
        """Read until the link has been quiet of anything but the vehicle's own stream for ``quiet_s``."""
        end = time.monotonic() + limit_s
        quiet_since = time.monotonic()
        while time.monotonic() < end and time.monotonic() - quiet_since < quiet_s:
            if [m for m in self.recv(0.1) if m.get_srcComponent() != 1 or m.get_srcSystem() != 1]:
                quiet_since = time.monotonic()

    # -- the burst -------------------------------------------------------------------------------------------
    def start_burst(self, targets: list[tuple[str, int]], bursts: list[list[bytes]]) -> None:
        self.thread = threading.Thread(target=self._burst, args=(targets, bursts), daemon=True)
        self.thread.start()

    def _burst(self, targets: list[tuple[str, int]], bursts: list[list[bytes]]) -> None:
        try:
            deadline = time.monotonic() + 120.0
            while not self.in_mission and time.monotonic() < deadline:
                self.recv(0.2)
            if not self.in_mission:
                return
            self.mission_at_start = self.mission(M.MAV_MISSION_TYPE_MISSION)  # the mission fly uploaded
            for addr, datagrams in zip([self.plant, *targets], bursts, strict=True):
                for i, d in enumerate(datagrams):
                    self.sock.sendto(d, addr)
                    self.sent += 1
                    if i % 10 == 9:
                        time.sleep(0.005)  # loopback drops what a receive buffer cannot hold: pace the burst
                        self.sock.setblocking(False)
                        try:  # the plant answers some (FTP, log lists, fence downloads): do not let them pile up
                            while self.sock.recv(65536):
                                pass
                        except BlockingIOError:
                            pass
            self.finished_at = time.monotonic()
        finally:
            self.done.set()

    def close(self) -> None:
        if self.thread is not None:
            self.thread.join(10.0)
        self.sock.close()


def test_hostile_setpoint_fence_log_and_ftp_frames_during_a_flight_change_nothing(tracker, tmp_path):
    rng = random.Random(SEED)
    bursts, wellformed = zip(*(hostile_frames(rng, N_PER_PORT) for _ in range(4)), strict=True)
    # the burst is what it says: every frame any parser can find in it is one the rules allow, read datagram by
    # datagram or as one stream (a broken CRC that happened to leave a valid order would show here)
    for b, n in zip(bursts, wellformed, strict=True):
        alone = parsed(b, stream=False)
        assert len([m for m in alone if not m.get_type().startswith("UNKNOWN_")]) == n
        assert all(harmless(m) for m in alone + parsed(b, stream=True))

    h = plant_by_hand(tracker, tmp_path)
    wait_log(tmp_path / "plant.log", "plant up", h.plant, 60)
    local = re.search(r"companion \S+ \(local \('[\d.]+', (\d+)\)\)", (tmp_path / "plant.log").read_text())
    assert local, (tmp_path / "plant.log").read_text()
    ground = Ground(h.gcs)
    try:
        end = time.monotonic() + 10.0
        while ground.plant is None and time.monotonic() < end:
            ground.recv(0.5)
        assert ground.plant is not None, "nothing from the plant's ground link in 10 s"
        before = ground.snapshot()  # before the flight: parameters, and the fence and rally points, if any
        ground.start_burst([("127.0.0.1", h.listen), ("127.0.0.1", int(local.group(1))), ("127.0.0.1", h.comp)],
                           list(bursts))
        companion = h.start("companion", ["companion", "--connect", f"udpin:127.0.0.1:{h.comp}", "--record",
                                          str(h.rec_c)])
        wait_log(tmp_path / "companion.log", "event connected", companion, 60)
        out = tmp_path / "fly"
        r = tracker.quadftc(["fly", *ARGV, "--connect", f"udpout:127.0.0.1:{h.listen}", "--plant-record",
                             str(h.rec_p), "--companion-record", str(h.rec_c), "--out", str(out), "--no-plots",
                             "--no-progress"])
        fly_ended = time.monotonic()
        assert ground.done.wait(60.0)
        assert ground.in_mission, "the mission was never seen running"
        assert ground.sent == 4 * N_PER_PORT
        assert ground.finished_at < fly_ended, "the burst outlasted the flight: lower N_PER_PORT or the pacing"
        assert r.code == 0, r.stderr[-3000:]
        assert h.plant.poll() is None and companion.poll() is None, "a daemon died under the burst"
        # what an invalid frame must not change; an upload the burst began may hold the plant's mission protocol
        # until it times out, so the fence and rally points are read again for a bounded while
        ground.drain()
        after = ground.snapshot()
        deadline = time.monotonic() + 20.0
        while after != {**before, "mission_type_0": after["mission_type_0"]} and time.monotonic() < deadline:
            time.sleep(1.0)
            ground.drain(0.2, 2.0)
            after = ground.snapshot()
    finally:
        ground.close()
    assert after["params"] == before["params"]
    for t in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        assert after[f"mission_type_{t}"] == before[f"mission_type_{t}"], t
    assert before["mission_type_0"] == ("items", ())  # nothing before fly uploaded the square
    assert ground.mission_at_start[0] == "items" and len(ground.mission_at_start[1]) >= 2
    assert after["mission_type_0"] == ground.mission_at_start
    for name in ("plant.log", "companion.log"):
        assert "Traceback" not in (tmp_path / name).read_text(), name
    compare_with_simulate(out, ARGV)
