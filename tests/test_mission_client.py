"""The GCS side of the mission protocol against a vehicle that follows https://mavlink.io/en/services/mission.html
literally (in this file, on loopback UDP), with lost, duplicated and out-of-order messages, rejections, a mute
vehicle and no vehicle at all; and the ``quadftc mission`` command as a process against the same vehicle."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import itertools
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from quadftc.ground import mission_files as mf
from quadftc.ground.mission_client import (
    MissionClient,
    MissionProtocolError,
    MissionRejectedError,
    NoVehicleError,
    ProtocolTimeouts,
    mission_result_text,
)
from quadrotor.mission import MissionItem
from support.ports import free_udp_port
from support.processes import stop_process

REPO = Path(__file__).resolve().parents[1]
SQUARE = mf.load_mission(REPO / "missions" / "square.plan").items
# Short timeouts keep the loss tests fast; the vehicle re-requests on its own (shorter) item timeout.
FAST = ProtocolTimeouts(default_s=0.3, item_s=0.1, retries=5)
VEHICLE_ITEM_TIMEOUT_S = 0.1


def msg_seq(msg) -> int | None:
    return getattr(msg, "seq", None)


@dataclass
class Faults:
    """What the network (or the vehicle) does wrong. Keys are (message type, seq or None for any seq)."""

    drop_out: dict[tuple[str, int | None], int] = field(default_factory=dict)  # vehicle -> GCS, how many
    drop_in: dict[tuple[str, int | None], int] = field(default_factory=dict)  # GCS -> vehicle, how many
    duplicate_late: frozenset[str] = frozenset()  # send these twice, the copy after the next message (reorder)
    mute: bool = False  # heartbeats, but never a mission answer
    heartbeat: bool = True
    request_type: str = "MISSION_REQUEST_INT"  # or the deprecated MISSION_REQUEST
    reject_item: dict[int, int] = field(default_factory=dict)  # seq -> MAV_MISSION_RESULT
    reack_duplicate_last_item: bool = True  # PX4 re-sends the ACK when the final item comes again
    noise: bool = False  # before each answer, mission messages that are not for this GCS


class SpecVehicle(threading.Thread):
    """A mission server per the devguide: requests items in order with a 250 ms (here shorter) timeout and
    5 re-requests, drops out-of-sequence items and re-requests the expected one, rejects with MISSION_ACK."""

    def __init__(self, url: str, faults: Faults | None = None, mission: list[MissionItem] | None = None,
                 current_seq: int = 0, sysid: int = 1, compid: int = 1):
        super().__init__(daemon=True)
        self.url = url
        self.faults = faults or Faults()
        self.mission = list(mission or [])
        self.current_seq = current_seq
        self.sysid, self.compid = sysid, compid
        self.sent: list[tuple[str, int | None]] = []
        self.received: list[tuple[str, int | None]] = []
        self.acks_received: list[int] = []
        self.stop_event = threading.Event()
        self.changed = threading.Condition()
        self.ready = threading.Event()
        self.error: BaseException | None = None
        self._late: list = []
        self._rx: dict | None = None  # upload in progress: count, expected, items, deadline, retries
        self._last_upload_count: int | None = None

    # --------------------------------------------------------------------------------------------- plumbing

    def run(self) -> None:
        try:
            self.conn = mavutil.mavlink_connection(self.url, source_system=self.sysid,
                                                   source_component=self.compid, dialect="common")
            self.ready.set()
            next_hb = 0.0
            while not self.stop_event.is_set():
                now = time.monotonic()
                if self.faults.heartbeat and now >= next_hb:
                    self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                                 mavlink.MAV_STATE_STANDBY)
                    next_hb = now + 0.2
                if self._rx is not None and now >= self._rx["deadline"]:
                    self._rx_timeout()
                msg = self.conn.recv_match(blocking=True, timeout=0.01)
                if msg is None or msg.get_type() == "BAD_DATA":
                    continue
                key = (msg.get_type(), msg_seq(msg))
                if self._take(self.faults.drop_in, key):
                    continue
                with self.changed:
                    self.received.append(key)
                    self.changed.notify_all()
                if self.faults.mute or getattr(msg, "target_system", self.sysid) not in (0, self.sysid):
                    continue
                if getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_MISSION:
                    continue
                self._handle(msg)
        except BaseException as exc:  # surfaced by the fixture
            self.error = exc
            self.ready.set()
        finally:
            if hasattr(self, "conn"):
                self.conn.close()

    def wait_until(self, predicate, timeout_s: float = 3.0) -> bool:
        """Wait (bounded) until ``predicate()`` holds for what this vehicle has received."""
        with self.changed:
            return self.changed.wait_for(predicate, timeout_s)

    @staticmethod
    def _take(rules: dict, key: tuple[str, int | None]) -> bool:
        for k in (key, (key[0], None)):
            if rules.get(k, 0) > 0:
                rules[k] -= 1
                return True
        return False

    def _out(self, msg) -> None:
        key = (msg.get_type(), msg_seq(msg))
        if self.faults.noise:
            # an error ACK for another GCS, and a geofence request for us: neither may disturb the transfer
            self.conn.mav.send(self.conn.mav.mission_ack_encode(42, 190, mavlink.MAV_MISSION_ERROR, 0))
            self.conn.mav.send(self.conn.mav.mission_request_int_encode(255, 190, 0, mavlink.MAV_MISSION_TYPE_FENCE))
        if self._take(self.faults.drop_out, key):
            return
        self.sent.append(key)  # logged before it leaves: whoever reacts to it sees it logged
        self.conn.mav.send(msg)
        late, self._late = self._late, []
        for copy in late:  # arrives after `msg`, though it was sent before: out of order
            self.sent.append((copy.get_type(), msg_seq(copy)))
            self.conn.mav.send(copy)
        if key[0] in self.faults.duplicate_late:
            self._late.append(msg)

    def _ack(self, result: int) -> None:
        self._out(self.conn.mav.mission_ack_encode(255, 190, result, 0))

    def _request(self, seq: int) -> None:
        if self.faults.request_type == "MISSION_REQUEST":
            self._out(self.conn.mav.mission_request_encode(255, 190, seq, 0))
        else:
            self._out(self.conn.mav.mission_request_int_encode(255, 190, seq, 0))

    # --------------------------------------------------------------------------------------------- protocol

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            if msg.count == 0:
                self._rx = None
                self.mission = []
                self._ack(mavlink.MAV_MISSION_ACCEPTED)
                return
            self._rx = {"count": msg.count, "expected": 0, "items": [], "retries": 5}
            self._rx_request()
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._rx_item(msg)
        elif kind in ("MISSION_REQUEST_LIST",):
            self._out(self.conn.mav.mission_count_encode(255, 190, len(self.mission), 0))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(self.mission):
                self._ack(mavlink.MAV_MISSION_INVALID_SEQUENCE)
                return
            i = self.mission[msg.seq]
            self._out(self.conn.mav.mission_item_int_encode(
                255, 190, i.seq, i.frame, i.command, int(i.seq == self.current_seq), i.autocontinue, i.param1,
                i.param2, i.param3, i.param4, i.x, i.y, i.z, 0))
        elif kind == "MISSION_ACK":
            with self.changed:
                self.acks_received.append(msg.type)
                self.changed.notify_all()
        elif kind == "MISSION_CLEAR_ALL":
            self._rx = None
            self.mission = []
            self._ack(mavlink.MAV_MISSION_ACCEPTED)

    def _rx_request(self) -> None:
        self._rx["deadline"] = time.monotonic() + VEHICLE_ITEM_TIMEOUT_S
        self._request(self._rx["expected"])

    def _rx_timeout(self) -> None:
        if self._rx["retries"] == 0:
            self._rx = None  # give up: back to idle, the old mission stays
            return
        self._rx["retries"] -= 1
        self._rx_request()

    def _rx_item(self, msg) -> None:
        rx = self._rx
        if rx is None:
            if (self.faults.reack_duplicate_last_item and self._last_upload_count is not None
                    and msg.seq == self._last_upload_count - 1):
                self._ack(mavlink.MAV_MISSION_ACCEPTED)
            return
        if msg.seq != rx["expected"]:
            self._rx_request()  # out of sequence: drop it, ask for the expected one
            return
        if msg.seq in self.faults.reject_item:
            self._rx = None
            self._ack(self.faults.reject_item[msg.seq])
            return
        rx["items"].append(MissionItem(seq=msg.seq, command=msg.command, frame=msg.frame, param1=msg.param1,
                                       param2=msg.param2, param3=msg.param3, param4=msg.param4, x=msg.x, y=msg.y,
                                       z=msg.z, autocontinue=msg.autocontinue, current=msg.current))
        rx["expected"] += 1
        rx["retries"] = 5
        if rx["expected"] == rx["count"]:
            self.mission = rx["items"]
            self._last_upload_count = rx["count"]
            self._rx = None
            self._ack(mavlink.MAV_MISSION_ACCEPTED)
        else:
            self._rx_request()


@pytest.fixture
def vehicle_factory() -> Iterator:
    started: list[SpecVehicle] = []

    def start(faults: Faults | None = None, mission: list[MissionItem] | None = None, *, gcs_listens: bool = True,
              **kw) -> tuple[SpecVehicle, str]:
        port = free_udp_port()
        # like sitl_plant / PX4 SITL: the vehicle sends to the GCS's port; or the other way round
        vehicle_url, gcs_url = ((f"udpout:127.0.0.1:{port}", f"udpin:127.0.0.1:{port}") if gcs_listens
                                else (f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"))
        v = SpecVehicle(vehicle_url, faults, mission, **kw)
        started.append(v)
        v.start()
        assert v.ready.wait(5.0) and v.error is None, v.error
        return v, gcs_url

    try:
        yield start
    finally:
        for v in started:
            v.stop_event.set()
        for v in started:
            v.join(5.0)
            assert not v.is_alive()
            assert v.error is None, v.error


def client(url: str, timeouts: ProtocolTimeouts = FAST, **kw) -> MissionClient:
    return MissionClient(url, heartbeat_timeout_s=3.0, timeouts=timeouts, **kw)


def requests_sent(v: SpecVehicle) -> list[int | None]:
    return [seq for kind, seq in v.sent if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]


# ------------------------------------------------------------------------------------------- clean links


@pytest.mark.parametrize("gcs_listens", [True, False], ids=["gcs-udpin", "gcs-udpout"])
def test_upload_download_clear_on_a_clean_link(vehicle_factory, gcs_listens: bool) -> None:
    v, url = vehicle_factory(gcs_listens=gcs_listens)
    with MissionClient(url, heartbeat_timeout_s=3.0) as c:  # the devguide's timeouts
        assert (c.target_system, c.target_component, c.vehicle_autopilot) == (1, 1, mavlink.MAV_AUTOPILOT_PX4)
        c.upload(SQUARE)
        assert c.stats.sent == {"MISSION_COUNT": 1, "MISSION_ITEM_INT": 5}
        assert c.stats.received == {"MISSION_REQUEST_INT": 5, "MISSION_ACK": 1}
        assert mf.same_items(v.mission, SQUARE)
        assert requests_sent(v) == [0, 1, 2, 3, 4]

        result = c.download()
        assert mf.same_items(result.items, SQUARE) and result.current_seq == 0
        assert c.stats.sent == {"MISSION_REQUEST_LIST": 1, "MISSION_REQUEST_INT": 5, "MISSION_ACK": 1}
        assert v.wait_until(lambda: v.acks_received == [mavlink.MAV_MISSION_ACCEPTED])

        c.clear()
        assert v.mission == []
        assert c.download().items == []
        assert c.stats.sent == {"MISSION_REQUEST_LIST": 1, "MISSION_ACK": 1}  # count 0: acknowledged at once


def test_upload_of_nothing_is_a_clear(vehicle_factory) -> None:
    v, url = vehicle_factory(mission=SQUARE)
    with client(url) as c:
        c.upload([])
    assert v.mission == [] and requests_sent(v) == []


def test_downloaded_mission_saved_in_either_format_loads_back(vehicle_factory, tmp_path: Path) -> None:
    odd = [replace(SQUARE[0], param4=float("nan"), param3=0.25), *SQUARE[1:3],
           replace(SQUARE[3], command=22, frame=3, z=float(np.float32(2.1)))]
    _v, url = vehicle_factory(mission=odd, current_seq=2)
    with client(url) as c:
        result = c.download()
    assert result.current_seq == 2 and all(i.current == 0 for i in result.items)
    assert mf.same_items(result.items, odd)
    for name in ("down.plan", "down.waypoints"):
        mf.save_mission(tmp_path / name, result.items)
        assert mf.same_items(mf.load_mission(tmp_path / name).items, odd)


def test_deprecated_mission_request_is_answered_with_mission_item_int(vehicle_factory) -> None:
    v, url = vehicle_factory(Faults(request_type="MISSION_REQUEST"))
    with client(url) as c:
        c.upload(SQUARE)
        assert c.stats.received["MISSION_REQUEST"] == 5 and c.stats.sent["MISSION_ITEM_INT"] == 5
    assert mf.same_items(v.mission, SQUARE)


def test_messages_for_other_systems_and_mission_types_are_ignored(vehicle_factory) -> None:
    _v, url = vehicle_factory(Faults(noise=True))
    with client(url) as c:
        c.upload(SQUARE)
        assert c.stats.sent == {"MISSION_COUNT": 1, "MISSION_ITEM_INT": 5}  # the geofence requests: unanswered
        assert mf.same_items(c.download().items, SQUARE)


# ------------------------------------------------------------------------------------------- lossy links


def test_lost_request_is_re_requested_by_the_vehicle(vehicle_factory) -> None:
    v, url = vehicle_factory(Faults(drop_out={("MISSION_REQUEST_INT", 2): 1}))
    with client(url) as c:
        c.upload(SQUARE)
        assert c.stats.sent["MISSION_ITEM_INT"] == 5
    assert requests_sent(v) == [0, 1, 2, 3, 4]  # the first request for 2 never left (dropped before logging)
    assert mf.same_items(v.mission, SQUARE)


def test_lost_item_is_re_requested_and_sent_again(vehicle_factory) -> None:
    v, url = vehicle_factory(Faults(drop_in={("MISSION_ITEM_INT", 1): 2}))
    with client(url) as c:
        c.upload(SQUARE)
        assert c.stats.sent["MISSION_ITEM_INT"] == 7  # item 1 three times
    assert requests_sent(v) == [0, 1, 1, 1, 2, 3, 4]
    assert mf.same_items(v.mission, SQUARE)


def test_lost_mission_count_is_sent_again(vehicle_factory) -> None:
    v, url = vehicle_factory(Faults(drop_in={("MISSION_COUNT", None): 2}))
    with client(url) as c:
        c.upload(SQUARE)
        assert c.stats.sent["MISSION_COUNT"] == 3
    assert mf.same_items(v.mission, SQUARE)


def test_lost_final_ack_is_recovered_by_sending_the_last_item_again(vehicle_factory) -> None:
    v, url = vehicle_factory(Faults(drop_out={("MISSION_ACK", None): 1}))
    with client(url) as c:
        c.upload(SQUARE)
        assert c.stats.sent["MISSION_ITEM_INT"] == 6 and c.stats.timeouts == 1
    assert mf.same_items(v.mission, SQUARE)


def test_lost_final_ack_without_re_ack_fails_in_bounded_time(vehicle_factory) -> None:
    _v, url = vehicle_factory(Faults(drop_out={("MISSION_ACK", None): 1}, reack_duplicate_last_item=False))
    with client(url) as c:
        with pytest.raises(MissionProtocolError, match=r"upload: no MISSION_ACK after the last item \(6 timeouts"):
            c.upload(SQUARE)
        assert c.stats.timeouts == 6  # bounded: the retries, each a timeout, and no more


def test_duplicated_out_of_order_requests(vehicle_factory) -> None:
    v, url = vehicle_factory(Faults(duplicate_late=frozenset({"MISSION_REQUEST_INT"})))
    with client(url) as c:
        c.upload(SQUARE)
        answered = c.stats.sent["MISSION_ITEM_INT"]
    assert mf.same_items(v.mission, SQUARE)
    assert answered > 5  # the stale requests were answered too, and the vehicle dropped those items
    late = requests_sent(v)
    assert any(b < a for a, b in itertools.pairwise(late))  # the vehicle's requests did arrive out of order


def test_download_with_lost_count_lost_items_and_late_duplicates(vehicle_factory) -> None:
    faults = Faults(drop_out={("MISSION_COUNT", None): 1, ("MISSION_ITEM_INT", 1): 2, ("MISSION_ITEM_INT", 3): 1},
                    duplicate_late=frozenset({"MISSION_ITEM_INT", "MISSION_COUNT"}))
    v, url = vehicle_factory(faults, mission=SQUARE)
    with client(url) as c:
        result = c.download()
        assert c.stats.sent["MISSION_REQUEST_LIST"] == 2
        assert c.stats.sent["MISSION_REQUEST_INT"] == 5 + 2 + 1
    assert mf.same_items(result.items, SQUARE)
    assert v.wait_until(lambda: v.acks_received == [mavlink.MAV_MISSION_ACCEPTED])


def test_lost_clear_ack(vehicle_factory) -> None:
    v, url = vehicle_factory(Faults(drop_out={("MISSION_ACK", None): 1}), mission=SQUARE)
    with client(url) as c:
        c.clear()
        assert c.stats.sent == {"MISSION_CLEAR_ALL": 2}
    assert v.mission == []


# ------------------------------------------------------------------------------------------- refusals


def test_rejected_upload_names_the_result_and_keeps_the_old_mission(vehicle_factory) -> None:
    old = SQUARE[:2]
    v, url = vehicle_factory(Faults(reject_item={2: mavlink.MAV_MISSION_INVALID_PARAM1}), mission=old)
    with client(url) as c, pytest.raises(MissionRejectedError) as info:
        c.upload(SQUARE)
    assert info.value.result == mavlink.MAV_MISSION_INVALID_PARAM1
    assert str(info.value) == "upload rejected by the vehicle: MAV_MISSION_INVALID_PARAM1: param1 has an invalid value."
    assert mf.same_items(v.mission, old)


def test_mission_result_words() -> None:
    assert mission_result_text(4) == "MAV_MISSION_NO_SPACE: Mission items exceed storage space."
    assert mission_result_text(200) == "MAV_MISSION_RESULT 200 (not a known result code)"


def test_mute_vehicle_fails_after_the_retries(vehicle_factory) -> None:
    v, url = vehicle_factory(Faults(mute=True))
    quick = ProtocolTimeouts(default_s=0.1, item_s=0.05, retries=5)
    with client(url, quick) as c:
        with pytest.raises(MissionProtocolError, match="did not request any item after MISSION_COUNT was sent 6"):
            c.upload(SQUARE)
        assert c.stats.sent == {"MISSION_COUNT": 6}
        with pytest.raises(MissionProtocolError, match="no MISSION_COUNT after MISSION_REQUEST_LIST was sent 6"):
            c.download()
        with pytest.raises(MissionProtocolError, match="no MISSION_ACK after MISSION_CLEAR_ALL was sent 6"):
            c.clear()
        # bounded: each operation gave up after its retries (the counts in the messages), no more
        assert c.stats.sent == {"MISSION_CLEAR_ALL": 6}  # the last operation's own
    assert v.wait_until(lambda: Counter(k for k, _ in v.received)["MISSION_COUNT"] == 6)


def test_no_vehicle_gives_a_clear_error_in_bounded_time(vehicle_factory) -> None:
    _v, url = vehicle_factory(Faults(heartbeat=False))
    with pytest.raises(NoVehicleError, match=rf"no vehicle answered on {url} within 0\.5 s"):
        MissionClient(url, heartbeat_timeout_s=0.5).connect()


def test_target_system_filter(vehicle_factory) -> None:
    v, url = vehicle_factory(sysid=7)
    with pytest.raises(NoVehicleError, match=r"no vehicle \(system 3\) answered"):
        MissionClient(url, heartbeat_timeout_s=0.5, target_system=3).connect()
    with MissionClient(url, heartbeat_timeout_s=3.0, target_system=7, timeouts=FAST) as c:
        c.upload(SQUARE)
    assert mf.same_items(v.mission, SQUARE)


def test_attach_to_a_connection_owned_elsewhere(vehicle_factory) -> None:
    v, url = vehicle_factory()
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common")
    try:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
        assert hb is not None
        with MissionClient.attach(conn, hb.get_srcSystem(), hb.get_srcComponent(), FAST) as c:
            c.upload(SQUARE)
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0) is not None  # still open
    finally:
        conn.close()
    assert mf.same_items(v.mission, SQUARE)


# ------------------------------------------------------------------------------------------- the command


def quadftc(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "MAVLINK20": "1"}
    return subprocess.run([sys.executable, "-m", "quadftc", "mission", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=REPO)


@pytest.mark.processes
def test_cli_upload_verify_download_clear(vehicle_factory, tmp_path: Path) -> None:
    v, url = vehicle_factory()
    up = quadftc("upload", "missions/square.plan", "--connect", url, "--verify")
    assert up.returncode == 0, up.stderr
    assert up.stdout.strip() == f"uploaded 5 items from missions/square.plan to system 1 on {url}, verified"
    assert mf.same_items(v.mission, SQUARE)
    for name in ("got.plan", "got.waypoints"):
        down = quadftc("download", str(tmp_path / name), "--connect", url)
        assert down.returncode == 0, down.stderr
        assert mf.same_items(mf.load_mission(tmp_path / name).items, SQUARE)
    clear = quadftc("clear", "--connect", url)
    assert clear.returncode == 0 and v.mission == []
    empty = quadftc("download", str(tmp_path / "none.plan"), "--connect", url)
    assert empty.returncode == 2 and "has no mission (MISSION_COUNT 0)" in empty.stderr
    assert not (tmp_path / "none.plan").exists()


@pytest.mark.processes
def test_cli_rejected_upload_prints_the_result_in_words(vehicle_factory) -> None:
    _v, url = vehicle_factory(Faults(reject_item={0: mavlink.MAV_MISSION_UNSUPPORTED_FRAME}))
    up = quadftc("upload", "missions/square.waypoints", "--connect", url)
    assert up.returncode == 2
    assert up.stderr == ("quadftc mission upload: error: upload rejected by the vehicle: "
                         "MAV_MISSION_UNSUPPORTED_FRAME: Coordinate frame is not supported.\n")


@pytest.mark.processes
def test_cli_no_vehicle_exits_2_in_bounded_time() -> None:
    url = f"udpin:127.0.0.1:{free_udp_port()}"
    run = quadftc("upload", "missions/square.plan", "--connect", url, "--timeout", "1", timeout=60)
    assert run.returncode == 2
    assert run.stderr == (f"quadftc mission upload: error: no vehicle answered on {url} within 1 s "
                          "(no autopilot HEARTBEAT)\n")


@pytest.mark.processes
@pytest.mark.parametrize("bad", ["nan", "unknown-frame", "empty", "out-of-range"])
def test_cli_bad_file_is_rejected_before_anything_is_sent(tmp_path: Path, bad: str) -> None:
    line = "0\t0\t6\t16\t10\t0\t0\t90\t47.3977420\t8.5455940\t0\t1"
    lines = {"nan": line.replace("47.3977420", "nan"), "unknown-frame": line.replace("\t6\t16", "\t77\t16"),
             "empty": "", "out-of-range": line.replace("8.5455940", "181")}
    path = tmp_path / "bad.waypoints"
    path.write_text("QGC WPL 110\n" + lines[bad] + "\n")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:  # where the vehicle would listen
        sink.bind(("127.0.0.1", 0))
        run = quadftc("upload", str(path), "--connect", f"udpout:127.0.0.1:{sink.getsockname()[1]}")
        sink.setblocking(False)
        with pytest.raises(BlockingIOError):  # the process has exited: anything it sent is already here
            sink.recv(4096)
    assert run.returncode == 2
    assert run.stderr.startswith(f"quadftc mission upload: error: {path}: ") and run.stderr.count("\n") == 1


@pytest.mark.processes
def test_cli_bad_arguments(tmp_path: Path) -> None:
    run = quadftc("download", str(tmp_path / "x.kml"), "--connect", "udpin:127.0.0.1:1")
    assert run.returncode == 2 and "unknown mission file type '.kml'" in run.stderr
    run = quadftc("upload", "missions/square.plan", "--timeout", "0")
    assert run.returncode == 2 and "--timeout 0.0 must be > 0 s" in run.stderr


# ------------------------------------------------------------------------------------------- the real plant


@pytest.fixture
def plant() -> Iterator[str]:
    """``python -m sitl_plant`` sending to a GCS port of ours; yields the URL the ground side listens on."""
    gcs_port, companion_port = free_udp_port(), free_udp_port()
    env = {**os.environ, "PYTHONPATH": str(REPO), "MAVLINK20": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "sitl_plant", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
                             "--companion", f"udpout:127.0.0.1:{companion_port}", "--log-level", "WARNING"],
                            env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        yield f"udpin:127.0.0.1:{gcs_port}"
        assert proc.poll() is None, f"sitl_plant exited early: {proc.stderr.read() if proc.stderr else ''}"
    finally:
        stop_process(proc)


@pytest.mark.processes
def test_round_trip_against_sitl_plant(plant: str, tmp_path: Path) -> None:
    with MissionClient(plant, heartbeat_timeout_s=10.0) as c:
        assert c.vehicle_autopilot == mavlink.MAV_AUTOPILOT_PX4
        c.upload(SQUARE)
        result = c.download()
        assert mf.same_items(result.items, SQUARE)
        # an item the file loader would refuse, sent anyway: the plant's refusal comes back in words
        with pytest.raises(MissionRejectedError, match=r"^upload rejected by the vehicle: MAV_MISSION_UNSUPPORTED: "
                                                       r"Command is not supported\.$"):
            c.upload([*SQUARE[:2], replace(SQUARE[2], command=mavlink.MAV_CMD_NAV_VTOL_TAKEOFF)])
        assert mf.same_items(c.download().items, SQUARE)  # the refused upload left the mission as it was
        c.clear()
        assert c.download().items == []
    # through the command: one format up, the other down
    up = quadftc("upload", "missions/square.waypoints", "--connect", plant, "--verify", "--timeout", "10")
    assert up.returncode == 0, up.stderr
    down = quadftc("download", str(tmp_path / "got.plan"), "--connect", plant, "--timeout", "10")
    assert down.returncode == 0, down.stderr
    assert mf.same_items(mf.load_mission(tmp_path / "got.plan").items, SQUARE)
