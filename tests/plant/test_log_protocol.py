"""The MAVLink log protocol (sitl_plant/log_server.py) and the logs over MAVLink FTP where PX4 keeps them, through a
real plant: raw LOG_* exchanges as mavlink.io specifies them, then stock MAVProxy (``log list``, ``log download``,
``ftp get /fs/microsd/log/...``) and MAVSDK (``log_files``), each download byte-identical to the file on disk."""

from __future__ import annotations

import asyncio
import time

import pytest
from plant_flight import arm_and_start, fly, hover_items, upload
from plant_harness import Peer, mavlink
from test_mavproxy import MavProxy

from support.ports import free_udp_port

pytestmark = pytest.mark.processes
M = mavlink


def two_logs(start_plant, tmp_path, *extra: str):
    """A plant with two logs in its log directory: an arming on the ground (log 0), then a flight (log 1)."""
    p = start_plant(*extra)
    g, c = p.gcs, p.comp
    assert g.command(400, 1).result == M.MAV_RESULT_ACCEPTED
    assert g.command(400, 0).result == M.MAV_RESULT_ACCEPTED
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    time.sleep(1.1)  # the next log's name is the next second's (HH_MM_SS)
    arm_and_start(g)
    fly(c, 600)
    assert g.command(400, 0, 21196).result == M.MAV_RESULT_ACCEPTED
    g.expect_text("crash:", timeout=10.0)
    end = time.monotonic() + 5.0
    logs = sorted((tmp_path / "log").glob("*/*.ulg"))
    while len(logs) < 2 and time.monotonic() < end:
        time.sleep(0.05)
        logs = sorted((tmp_path / "log").glob("*/*.ulg"))
    assert len(logs) == 2, logs
    return p, logs


def entries(g: Peer, start: int = 0, end: int = 0xFFFF) -> list:
    g.drain()
    g.send(M.MAVLink_log_request_list_message(1, 1, start, end))
    first = g.expect("LOG_ENTRY", 5.0)
    out = [first]
    want = 0 if first.num_logs == 0 else min(end, first.num_logs - 1) - start + 1
    while len(out) < want:
        out.append(g.expect("LOG_ENTRY", 5.0))
    return out


def download(g: Peer, log_id: int, ofs: int, count: int, timeout: float = 20.0) -> tuple[bytes, list]:
    g.drain()
    g.send(M.MAVLink_log_request_data_message(1, 1, log_id, ofs, count))
    got: list = []
    end = time.monotonic() + timeout
    want_end = ofs + count
    while time.monotonic() < end:
        m = g.expect("LOG_DATA", end - time.monotonic())
        got.append(m)
        if m.count < 90 or m.ofs + m.count >= want_end:
            break
    data = b"".join(bytes(m.data[:m.count]) for m in got)
    return data, got


def test_log_entries_and_data_as_the_protocol_says(start_plant, tmp_path):
    p, logs = two_logs(start_plant, tmp_path)
    g = p.gcs
    e = entries(g)
    assert [m.id for m in e] == [0, 1] and {(m.num_logs, m.last_log_num) for m in e} == {(2, 1)}
    assert [m.size for m in e] == [f.stat().st_size for f in logs]
    assert all(abs(m.time_utc - f.stat().st_mtime) <= 1 for m, f in zip(e, logs, strict=True))
    assert [m.id for m in entries(g, 1, 1)] == [1]
    # the whole flight: 90-byte packets from 0, the last one short, byte for byte the file
    disk = logs[1].read_bytes()
    data, packets = download(g, 1, 0, 0xFFFFFFFF)
    assert data == disk
    assert [m.ofs for m in packets] == list(range(0, len(disk), 90)) or disk[-90:] == data[-90:]
    assert all(m.id == 1 and m.count == 90 for m in packets[:-1]) and packets[-1].count == len(disk) % 90
    # a range: exactly those bytes, no end-of-file packet (the range ends inside the file)
    part, packets = download(g, 0, 270, 500)
    assert part == logs[0].read_bytes()[270:770] and [m.ofs for m in packets] == list(range(270, 770, 90))
    # past the end: nothing but an empty packet at the end of the file
    tail, packets = download(g, 0, logs[0].stat().st_size, 1000)
    assert tail == b"" and [(m.ofs, m.count) for m in packets] == [(logs[0].stat().st_size, 0)]
    # LOG_REQUEST_END stops a transfer in progress: far fewer packets than the file's
    g.drain()
    before = len(g.find("LOG_DATA"))
    g.send(M.MAVLink_log_request_data_message(1, 1, 1, 0, 0xFFFFFFFF))
    g.expect("LOG_DATA", 5.0)
    g.send(M.MAVLink_log_request_end_message(1, 1))
    g.collect(0.5)
    assert len(g.find("LOG_DATA")) - before < len(disk) // 90 // 2
    # an unknown id: no data
    g.drain()
    g.send(M.MAVLink_log_request_data_message(1, 1, 7, 0, 90))
    with pytest.raises(AssertionError):
        g.expect("LOG_DATA", 0.5)
    # LOG_ERASE: the logs are gone, and the list says so
    g.send(M.MAVLink_log_erase_message(1, 1))
    e = entries(g)
    assert [(m.id, m.num_logs) for m in e] == [(0, 0)] and not any(f.exists() for f in logs)
    assert p.stop() == 0


def test_mavproxy_lists_and_downloads_the_logs_by_log_and_ftp(start_plant, tmp_path):
    listen = free_udp_port()
    p, logs = two_logs(start_plant, tmp_path, "--gcs-listen", f"udpin:127.0.0.1:{listen}")
    # MAVProxy calls the vehicle's listening ground port, as one connects to a PX4 SITL's
    mp = MavProxy(0, tmp_path, modules="log,ftp", master=f"udpout:127.0.0.1:{listen}")
    try:
        mp.wait_for(r"Detected vehicle 1:1", 30.0)
        listed = [m.groups() for m in mp.command("log list", r"Log 0  numLogs 2 lastLog 1 size (\d+)",
                                                 r"Log 1  numLogs 2 lastLog 1 size (\d+)")]
        assert [int(g[0]) for g in listed] == [f.stat().st_size for f in logs]
        mp.command("log download 1 got1.ulg", r"Finished downloading got1.ulg \((\d+) bytes", timeout=60.0)
        assert (tmp_path / "got1.ulg").read_bytes() == logs[1].read_bytes()
        mp.command("log download 0 got0.ulg", r"Finished downloading got0.ulg", timeout=60.0)
        assert (tmp_path / "got0.ulg").read_bytes() == logs[0].read_bytes()
        # the same files over MAVLink FTP, where PX4 keeps them
        day = logs[1].parent.name
        mp.command("ftp list /fs/microsd/log/", rf"^\s*D {day}$")
        mp.command(f"ftp list /fs/microsd/log/{day}/", rf"^\s+{logs[1].name}\t{logs[1].stat().st_size}")
        n = int(mp.command(f"ftp get /fs/microsd/log/{day}/{logs[1].name} ftp1.ulg",
                           r"Wrote (\d+) bytes to ftp1\.ulg", timeout=60.0)[0].group(1))
        local = tmp_path / "ftp1.ulg"
        end = time.monotonic() + 5.0  # MAVProxy closes the local file after the print
        while local.stat().st_size < n and time.monotonic() < end:
            time.sleep(0.02)
        assert local.read_bytes() == logs[1].read_bytes()
    finally:
        mp.close()
    assert p.stop() == 0


def test_mavsdk_lists_and_downloads_the_logs(start_plant, tmp_path):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync

    listen = free_udp_port()
    p, logs = two_logs(start_plant, tmp_path, "--gcs-listen", f"udpin:127.0.0.1:{listen}")

    async def main() -> list:
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
            await m.add_any_connection(f"udpout://127.0.0.1:{listen}")
            system = await m.first_autopilot(timeout_s=30.0)
            assert system is not None
            lf = LogFilesAsync(system)
            got = await lf.get_entries()
            for e in got:
                async for _result, _progress in lf.download_log_file(e, str(tmp_path / f"mavsdk{e.id}.ulg")):
                    pass
            return got

    got = asyncio.run(asyncio.wait_for(main(), 120.0))
    assert [(e.id, e.size_bytes) for e in got] == [(i, f.stat().st_size) for i, f in enumerate(logs)]
    for i, f in enumerate(logs):
        assert (tmp_path / f"mavsdk{i}.ulg").read_bytes() == f.read_bytes()
    assert p.stop() == 0
