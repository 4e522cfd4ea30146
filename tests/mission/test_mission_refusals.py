"""The ground side of the mission protocol refused: a rejected upload named in words, a mute vehicle, no vehicle
at all, another system's vehicle, a connection owned elsewhere."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from collections import Counter

import pytest
from mission_vehicle import FAST, SQUARE, Faults, client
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
