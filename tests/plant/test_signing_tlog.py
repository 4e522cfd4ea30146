"""MAVLink 2 signing (unsigned frames rejected and counted) and the .tlog, read back by pymavlink's mavlogdump."""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from plant_flight import arm_and_start, fly, hover_items, upload
from plant_harness import Peer, mavlink

from sitl_plant.links import signing_key
from support.processes import child_env

pytestmark = pytest.mark.processes
M = mavlink
KEY_HEX = "5a" * 32


def test_signed_links_reject_unsigned_and_wrong_key(start_plant):
    key = signing_key(KEY_HEX)
    p = start_plant("--signing-key", KEY_HEX, gcs_key=key, comp_key=key)
    g, c = p.gcs, p.comp
    hb = g.expect("HEARTBEAT")
    assert hb.get_signed(), "the plant signs what it sends"
    g.send(M.MAVLink_param_request_read_message(1, 1, b"SIM_FAULT_GAMMA", -1))
    assert g.expect("PARAM_VALUE").get_signed()
    # an unsigned ground station and one with the wrong key write to the same port: ignored
    for peer in (Peer(sysid=240), Peer(sysid=241, key=signing_key("another passphrase"))):
        p.peers.append(peer)
        peer.send(M.MAVLink_param_set_message(1, 1, b"SIM_FAULT_GAMMA", 0.9, M.MAV_PARAM_TYPE_REAL32), g.remote)
        peer.send(M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), g.remote)
        assert not [m for m in peer.collect(0.5) if m.get_type() in ("PARAM_VALUE", "COMMAND_ACK")]
    g.send(M.MAVLink_param_request_read_message(1, 1, b"SIM_FAULT_GAMMA", -1))
    assert g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "SIM_FAULT_GAMMA").param_value == 0.0
    assert not g.expect("HEARTBEAT").base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    # what the signed companion says reaches the ground, its signature intact
    c.send(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"companion: signed hello", 0, 0))
    g.expect_text("companion: signed hello")
    (said,) = g.find("STATUSTEXT", lambda m: m.text == "companion: signed hello")
    assert said.get_signed() and said.get_srcComponent() == 196
    # the signed companion flies in lockstep (the plant's hand-signed triple, checked here by pymavlink)
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    seen = fly(c, 50)
    assert [s.hsq.time_usec for s in seen] == [k * 4000 for k in range(50)]
    assert all(s.hsq.get_signed() and s.lpn.get_signed() for s in seen)
    assert p.stop() == 0
    m = re.search(r"link gcs: \d+ packets in, \d+ bad, (\d+) rejected", p.log())
    assert m and int(m.group(1)) == 4


def test_tlog_both_directions_readable_by_mavlogdump(start_plant, tmp_path):
    tlog = tmp_path / "flight.tlog"
    p = start_plant("--tlog", str(tlog))
    g, c = p.gcs, p.comp
    g.send(M.MAVLink_param_request_list_message(1, 1))
    g.expect("PARAM_VALUE")
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    fly(c, 100)
    assert p.stop() == 0
    dump = Path(sys.executable).with_name("mavlogdump.py")
    r = subprocess.run([sys.executable, str(dump), "--no-bad-data", str(tlog)], capture_output=True, text=True,
                       timeout=120, env=child_env())
    assert r.returncode == 0, r.stderr
    types = {line.split("{")[0].split()[-1] for line in r.stdout.splitlines() if "{" in line}
    # out: autopilot stream, state triple, protocol answers; in: the ground's requests and the companion's answers
    for t in ("HEARTBEAT", "HIL_STATE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED", "PARAM_VALUE", "COMMAND_ACK",
              "MISSION_REQUEST_INT", "PARAM_REQUEST_LIST", "MISSION_COUNT", "MISSION_ITEM_INT", "COMMAND_LONG",
              "HIL_ACTUATOR_CONTROLS"):
        assert t in types, t
    n_act = sum(1 for line in r.stdout.splitlines() if "HIL_ACTUATOR_CONTROLS" in line)
    # every answer is logged; on a busy machine the plant resends a late state and the peer answers it again, so
    # an answer may be logged twice, but each of the 100 states has one
    assert n_act >= 100
    # timestamps: 8-byte big-endian microseconds, non-decreasing, now-ish
    from pymavlink import mavutil
    mlog = mavutil.mavlink_connection(str(tlog))
    stamps, answered = [], set()
    while (m := mlog.recv_match()) is not None:
        stamps.append(m._timestamp)
        if m.get_type() == "HIL_ACTUATOR_CONTROLS":
            answered.add(m.time_usec)
    assert answered == {k * 4000 for k in range(100)}
    assert len(stamps) >= 400  # at least the 100 state triples and the 100 answers
    assert all(b >= a for a, b in itertools.pairwise(stamps))
    assert abs(stamps[-1] - time.time()) < 120
