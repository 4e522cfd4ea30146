"""``quadftc mission`` as a process against the protocol's vehicle and against a real sitl_plant."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import socket
from dataclasses import replace
from pathlib import Path

import pytest
from mission_vehicle import (
    SQUARE,
    Faults,
    quadftc,
)
from pymavlink.dialects.v20 import common as mavlink

from quadftc.ground import mission_files as mf
from quadftc.ground.mission_client import (
    MissionClient,
    MissionRejectedError,
)
from support.ports import free_udp_port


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
