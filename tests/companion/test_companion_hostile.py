"""Hostile datagrams at the companion (issue 17, finding 1): mission-protocol frames that claim to be the vehicle,
with a NaN latitude, sent straight to the companion's port or routed to it through the plant's ground link. The
companion must neither die nor take the mission from anyone but the autopilot it talks to (system, component and
address)."""

from __future__ import annotations

import json
import math
import random
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from companion_stack import mavlink, square_items, start_flight, wait_log
from flight_records import in_process_flight, read_plant_record

from support.ports import free_udp_port

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fuzz_frames import garbage

pytestmark = pytest.mark.processes


def _spoofed_mission(sysid: int, compid: int) -> list[bytes]:
    """MISSION_ACK (makes the companion download), MISSION_COUNT 1, a float MISSION_ITEM with a NaN latitude; twice
    (six datagrams), all addressed to the companion (system 1, component 191)."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    out = []
    for _ in range(2):
        for m in (mavlink.MAVLink_mission_ack_message(1, 191, mavlink.MAV_MISSION_ACCEPTED, 0),
                  mavlink.MAVLink_mission_count_message(1, 191, 1, 0),
                  mavlink.MAVLink_mission_item_message(1, 191, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 16, 0, 1,
                                                       0, 0, 0, 0, math.nan, 8.5, 2.0, 0)):
            out.append(bytes(m.pack(mav)))
            mav.seq = (mav.seq + 1) & 0xFF
    return out


def _download_after_upload(f, offset: int) -> list[str]:
    """Upload the square again and wait for the companion's download of it; the downloads logged since ``offset``.
    Datagrams are handled in order: by the time that download is done, whatever came before it was handled."""
    f.gcs.upload(square_items())
    deadline = time.monotonic() + 20.0
    while "event mission_downloaded" not in f.companion.log()[offset:]:
        assert f.companion.alive(), f.companion.log()[-3000:]
        assert time.monotonic() < deadline, "no download after the new upload"
        f.gcs.recv(None, 0.05)
    return [ln for ln in f.companion.log()[offset:].splitlines() if "event mission_downloaded" in ln]


def test_spoofed_mission_frames_and_fuzz_neither_kill_nor_change_the_companion(procs):
    """The six datagrams, claiming the vehicle's ids (1, 1) from another address and then (1, 2) routed through
    the plant's listening ground port (the plant forwards what is addressed to the companion; its own ids it would
    not forward); then seeded fuzz (tests/fuzz_frames.py, spoofed vehicle and companion ids among it) at the
    companion's port. The companion stays up, takes the mission only from the vehicle, counts and drops the rest,
    and then flies as the in-process loop does, bit for bit."""
    listen = free_udp_port()
    f = start_flight(procs, plant_args=("--gcs-listen", f"udpin:127.0.0.1:{listen}"))
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        attacker.bind(("127.0.0.1", 0))
        wait_log(f.companion, "'count': 5", 20.0)  # the mission the ground uploaded is in
        for frames, to in ((_spoofed_mission(1, 1), ("127.0.0.1", f.companion_port)),
                           (_spoofed_mission(1, 2), ("127.0.0.1", listen))):
            offset = len(f.companion.log())
            for d in frames:
                attacker.sendto(d, to)
            downloads = _download_after_upload(f, offset)
            assert downloads and all("'count': 5" in ln for ln in downloads), downloads
            assert f.companion.alive() and f.plant.alive()
        offset = len(f.companion.log())
        t0 = time.monotonic()
        for i, d in enumerate(garbage(random.Random(20261215), 3000)):
            attacker.sendto(d, ("127.0.0.1", f.companion_port))
            if i % 50 == 49:
                time.sleep(0.005)  # loopback drops what a receive buffer cannot hold: pace the burst
        assert time.monotonic() - t0 < 60
        assert f.companion.alive(), f.companion.log()[-3000:]
        assert "event mission_downloaded" not in f.companion.log()[offset:]  # the mission held is the same
        f.start_mission()
        f.fly_until(3.0)
        f.finish()
    finally:
        attacker.close()
        f.gcs.close()
    assert "Traceback" not in f.companion.log()
    link = json.loads(f.stats_path.read_text())["link"]
    assert link["rx_foreign"] >= 12 and link["rx_errors"] == 0, link  # each spoofed frame counted and dropped
    _, states, _ = read_plant_record(f.plant_record)
    xs, _, _, _ = in_process_flight(len(states))
    np.testing.assert_array_equal(states[:, 1:13], xs)
