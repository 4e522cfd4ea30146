"""The ground side of the mission protocol against a vehicle that follows it literally, on a clean link: upload,
download and clear either way round, the deprecated MISSION_REQUEST, messages for others ignored."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mission_vehicle import SQUARE, Faults, client, requests_sent
from pymavlink.dialects.v20 import common as mavlink

from quadftc.ground import mission_files as mf
from quadftc.ground.mission_client import (
    MissionClient,
)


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
