"""The ground side of the mission protocol on a lossy link: each lost message recovered as the protocol says,
duplicated and out-of-order requests, and a bounded failure where it cannot be."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import itertools

import pytest
from mission_vehicle import (
    SQUARE,
    Faults,
    client,
    requests_sent,
)
from pymavlink.dialects.v20 import common as mavlink

from quadftc.ground import mission_files as mf
from quadftc.ground.mission_client import (
    MissionProtocolError,
)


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
