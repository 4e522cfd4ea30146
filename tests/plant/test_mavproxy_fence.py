"""Stock MAVProxy's ``fence`` and ``rally`` modules against the plant, commands fed on stdin: load a plan from a
``QGC WPL 110`` file, list it back from the vehicle, clear it; its fence module reads SYS_STATUS's GEOFENCE bits
("fence present", "fence enabled", "fence removed"), and the mission the vehicle holds stays as it was."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_fence_rally import a_fence, rally_points
from test_mavproxy import MavProxy

from quadrotor.mission import MissionItem
from support.ports import free_udp_port

pytestmark = pytest.mark.processes
ROW = r"^(\d+) (\d+) ([-\d.]+) ([-\d.]+) ([-\d.]+) p1=([-\d.]+)"


def write_plan(path: Path, items: list[MissionItem]) -> None:
    """The ``QGC WPL 110`` file MAVProxy's loaders read (seq, current, frame, command, p1-p4, lat, lon, alt, auto)."""
    lines = ["QGC WPL 110"]
    for it in items:
        lines.append("\t".join(str(v) for v in (it.seq, 0, it.frame, it.command, it.param1, it.param2, it.param3,
                                                it.param4, f"{it.x * 1e-7:.7f}", f"{it.y * 1e-7:.7f}", it.z,
                                                it.autocontinue)))
    path.write_text("\n".join(lines) + "\n")


def check_rows(mp: MavProxy, items: list[MissionItem], since: int) -> None:
    rows = []
    for _ in items:
        rows.append(mp.wait_for(ROW, since=since if not rows else None))
    for got, want in zip(rows, items, strict=True):
        cmd, frame, lat, lon, alt, p1 = got.groups()
        assert (int(cmd), int(frame)) == (want.command, want.frame)
        # MAVProxy's int(lat * 1e7) truncates: a plan through it is within one step of the file (1.1 cm)
        assert float(lat) == pytest.approx(want.x * 1e-7, abs=1.5e-7)
        assert float(lon) == pytest.approx(want.y * 1e-7, abs=1.5e-7)
        assert float(alt) == pytest.approx(want.z)
        assert float(p1) == pytest.approx(want.param1)


def test_mavproxy_fence_and_rally_load_list_clear(start_plant, tmp_path):
    mp_port = free_udp_port()
    p = start_plant("--gcs", f"udpout:127.0.0.1:{mp_port}", wait=False)
    fence_file, rally_file = tmp_path / "fence.txt", tmp_path / "rally.txt"
    write_plan(fence_file, a_fence())
    write_plan(rally_file, rally_points())
    mp = MavProxy(mp_port, tmp_path, modules="fence,rally,wp,param")
    try:
        mp.wait_for(r"Detected vehicle 1:1", 30.0)
        mp.command(f"fence load {fence_file}", r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED", r"fence present",
                   r"fence enabled")
        k = mp.mark()
        mp.cmd("fence list")
        mp.wait_for(r"Requesting 6 fence items", since=k)
        check_rows(mp, a_fence(), k)
        k = mp.mark()
        mp.cmd(f"rally load {rally_file}")
        mp.wait_for(r"Got MISSION_ACK: TYPE_RALLY: ACCEPTED", since=k)
        k = mp.mark()
        mp.cmd("rally list")
        mp.wait_for(r"Requesting 2 rally items", since=k)
        check_rows(mp, rally_points(), k)
        mp.command("fence clear", r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED", r"fence removed")
        mp.command("fence list", r"Requesting 0 fence items")
        mp.command("rally list", r"Requesting 2 rally items")  # the rally points stay
        mp.command("rally clear", r"Got MISSION_ACK: TYPE_RALLY: ACCEPTED")
        mp.command("rally list", r"Requesting 0 rally items")
        mp.command("wp list", r"Requesting 0 waypoints")  # no mission appeared on the way
    finally:
        mp.close()
    assert p.stop() == 0
    log = p.log()
    assert "fence: 6 items accepted" in log and "rally: 2 items accepted" in log
    assert "fence rejected" not in log and "rally rejected" not in log
