"""The mission protocol against the devguide, with a pymavlink ground station that loses, repeats and reorders."""

from __future__ import annotations

import math
import time

import pytest
from plant_flight import hover_items, item_int, upload
from plant_harness import Peer, mavlink

from quadrotor.mission import MissionItem

pytestmark = pytest.mark.processes
M = mavlink


def _download(g: Peer, deprecated: bool = False) -> list:
    g.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    n = g.expect("MISSION_COUNT").count
    out = []
    for seq in range(n):
        if deprecated:
            g.send(M.MAVLink_mission_request_message(1, 1, seq, 0))
            out.append(g.expect("MISSION_ITEM", cond=lambda m, s=seq: m.seq == s))
        else:
            g.send(M.MAVLink_mission_request_int_message(1, 1, seq, 0))
            out.append(g.expect("MISSION_ITEM_INT", cond=lambda m, s=seq: m.seq == s))
    g.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, 0))
    return out


def test_upload_then_download_both_ways(start_plant):
    g = start_plant().gcs
    items = hover_items(z=3.0)
    assert upload(g, items) == M.MAV_MISSION_ACCEPTED
    got = _download(g)
    assert [(m.seq, m.command, m.frame, m.x, m.y, m.z, m.param1, m.param4) for m in got] == \
        [(i.seq, i.command, i.frame, i.x, i.y, i.z, i.param1, i.param4) for i in items]
    assert [m.current for m in got] == [1, 0, 0]  # PX4 convention: seq 0 is the first item, not home
    old = _download(g, deprecated=True)
    assert [m.get_type() for m in old] == ["MISSION_ITEM"] * 3
    # float32 degrees: ~4 mm of precision lost, which is why MISSION_ITEM is deprecated
    assert [round(m.x * 1e7) for m in old] == pytest.approx([i.x for i in items], abs=50)
    assert [m.z for m in old] == [3.0, 3.0, 3.0]
    g.send(M.MAVLink_mission_request_int_message(1, 1, 3, 0))
    assert g.expect("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE


def test_upload_with_float_items(start_plant):
    g = start_plant().gcs
    items = hover_items()
    g.send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
    while True:
        m = g.expect(("MISSION_REQUEST_INT", "MISSION_ACK"))
        if m.get_type() == "MISSION_ACK":
            break
        it = items[m.seq]
        g.send(M.MAVLink_mission_item_message(1, 1, it.seq, it.frame, it.command, 0, 1, it.param1, it.param2,
                                              it.param3, it.param4, it.x * 1e-7, it.y * 1e-7, it.z, 0))
    assert m.type == M.MAV_MISSION_ACCEPTED
    assert [d.x for d in _download(g)] == pytest.approx([i.x for i in items], abs=50)


def test_lost_duplicated_and_out_of_order_items(start_plant):
    g = start_plant().gcs
    items = hover_items()
    g.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    r = g.expect("MISSION_REQUEST_INT")
    assert r.seq == 0 and (r.target_system, r.target_component) == (255, 190)
    g.send(item_int(items[1]))  # out of order: ignored, 0 re-requested at once
    assert g.expect("MISSION_REQUEST_INT").seq == 0
    g.send(item_int(items[0]))
    assert g.expect("MISSION_REQUEST_INT").seq == 1
    t0 = time.monotonic()  # before the plant's request below, so before its retry timer starts
    g.send(item_int(items[0]))  # duplicate of the previous item: ignored, 1 asked for again
    assert g.expect("MISSION_REQUEST_INT").seq == 1
    # lost item: the ground says nothing; the plant re-requests after its retry timeout (250 ms), never before
    # (the 2 s only bounds the wait: a busy machine may delay the re-request, not advance it)
    r = g.expect("MISSION_REQUEST_INT", timeout=2.0)
    assert r.seq == 1 and time.monotonic() - t0 >= 0.25
    g.send(item_int(items[1]))
    assert g.expect("MISSION_REQUEST_INT").seq == 2
    g.send(item_int(items[2]))
    ack = g.expect("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, 0)
    # the final ACK was "lost": the ground resends its last item and gets the ACK again
    g.send(item_int(items[2]))
    assert g.expect("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert len(_download(g)) == 3


def test_silent_ground_times_out_and_keeps_old_mission(start_plant):
    g = start_plant().gcs
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    g.send(M.MAVLink_mission_count_message(1, 1, 5, 0))
    t0 = time.monotonic()
    ack = g.expect("MISSION_ACK", timeout=10.0)
    waited = time.monotonic() - t0
    assert ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert 4.5 <= waited <= 7.0
    requests = g.find("MISSION_REQUEST_INT", cond=lambda m: m.seq == 0)
    assert len(requests) >= 10  # every 250 ms for 5 s
    assert len(_download(g)) == 3


def _bad(item: MissionItem, **kw) -> MissionItem:
    d = dict(item.__dict__)
    d.update(kw)
    return MissionItem(**d)


@pytest.mark.parametrize(("change", "result"), [
    ({"command": 84}, M.MAV_MISSION_UNSUPPORTED),  # NAV_VTOL_TAKEOFF (183 DO_SET_SERVO is now skipped, as PX4)
    ({"frame": 1}, M.MAV_MISSION_UNSUPPORTED_FRAME),
    ({"param1": -1.0}, M.MAV_MISSION_INVALID_PARAM1),
    ({"param1": math.nan}, M.MAV_MISSION_INVALID_PARAM1),
    ({"x": 950_000_000}, M.MAV_MISSION_INVALID_PARAM5_X),
    ({"y": -1_850_000_000}, M.MAV_MISSION_INVALID_PARAM6_Y),
    ({"z": math.inf}, M.MAV_MISSION_INVALID_PARAM7),
    ({"param4": math.inf}, M.MAV_MISSION_INVALID_PARAM4),
])
def test_invalid_item_rejected_and_old_mission_kept(start_plant, change, result):
    g = start_plant().gcs
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    items = [*hover_items(z=5.0), _bad(hover_items()[2], seq=3, **change)]
    assert upload(g, items) == result
    st = g.find("STATUSTEXT", cond=lambda m: "mission rejected" in m.text or "mission item 3" in m.text)
    assert st, "the rejection is explained"
    kept = _download(g)
    assert len(kept) == 3 and kept[0].z == 2.0


def test_other_plan_types_refused_and_clear(start_plant):
    """Fence and rally plans have their own tests (test_fence_rally.py); a type MAVLink does not define is refused."""
    g = start_plant().gcs
    for t in (3, 254):
        g.send(M.MAVLink_mission_count_message(1, 1, 2, t))
        ack = g.expect("MISSION_ACK")
        assert (ack.type, ack.mission_type) == (M.MAV_MISSION_UNSUPPORTED, t)
        g.send(M.MAVLink_mission_request_list_message(1, 1, t))
        assert g.expect("MISSION_ACK").type == M.MAV_MISSION_UNSUPPORTED
        g.send(M.MAVLink_mission_clear_all_message(1, 1, t))
        assert g.expect("MISSION_ACK").type == M.MAV_MISSION_UNSUPPORTED
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    g.send(M.MAVLink_mission_clear_all_message(1, 1, 0))
    assert g.expect("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert _download(g) == []
    g.send(M.MAVLink_mission_count_message(1, 1, 60_000, 0))
    assert g.expect("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE


def test_second_ground_station_cannot_interleave_an_upload(start_plant):
    p = start_plant()
    g = p.gcs
    other = Peer(sysid=254)
    p.peers.append(other)
    g.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    g.expect("MISSION_REQUEST_INT")
    # the plant's GCS link answers whoever writes to it: the other station at its own address
    other.send(M.MAVLink_mission_count_message(1, 1, 2, 0), g.remote)
    ack = other.expect("MISSION_ACK")
    assert (ack.type, ack.target_system) == (M.MAV_MISSION_DENIED, 254)
    items = hover_items()
    for it in items:
        g.send(item_int(it))
    assert g.expect("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
