"""The fence and rally plans against the mission protocol (https://mavlink.io/en/services/mission.html): a pymavlink
ground station uploads, downloads and clears each type, ``mission_type`` on every message both ways, each plan kept
apart from the mission and the other as PX4 keeps them; PX4's checks (vertex counts, global frames, the commands a
plan may hold) with the result code and a STATUSTEXT naming the item; partial uploads timing out; the parameters."""

from __future__ import annotations

import math
import time

import pytest
from plant_flight import hover_items, upload
from plant_harness import Peer, mavlink

from quadrotor.geodetic import Home, enu_to_geodetic
from quadrotor.mission import MissionItem

pytestmark = pytest.mark.processes
M = mavlink
FENCE, RALLY, ALL = M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY, M.MAV_MISSION_TYPE_ALL
HOME = Home()


def point(e: float, n: float) -> tuple[int, int]:
    lat, lon, _ = enu_to_geodetic(e, n, 0.0, HOME)
    return round(lat * 1e7), round(lon * 1e7)


def fence_item(seq: int, command: int, param1: float, e: float, n: float, frame: int = 0) -> MissionItem:
    x, y = point(e, n)
    return MissionItem(seq=seq, command=command, frame=frame, param1=param1, param2=0.0, param3=0.0, param4=0.0,
                       x=x, y=y, z=0.0, autocontinue=0)


def square(first_seq: int, half: float, command: int = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
           centre: tuple[float, float] = (0.0, 0.0)) -> list[MissionItem]:
    ce, cn = centre
    corners = [(ce - half, cn - half), (ce + half, cn - half), (ce + half, cn + half), (ce - half, cn + half)]
    return [fence_item(first_seq + i, command, 4.0, e, n) for i, (e, n) in enumerate(corners)]


def a_fence() -> list[MissionItem]:
    """A 40 m square about home, an exclusion circle 10 m across 15 m east, the return point PX4 keeps unused."""
    return [*square(0, 20.0), fence_item(4, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 5.0, 15.0, 0.0),
            fence_item(5, M.MAV_CMD_NAV_FENCE_RETURN_POINT, 0.0, 1.0, 1.0)]


def rally_points() -> list[MissionItem]:
    out = []
    for seq, (e, n, z) in enumerate([(3.0, 4.0, 0.0), (-6.0, 0.0, 5.0)]):
        x, y = point(e, n)
        out.append(MissionItem(seq=seq, command=M.MAV_CMD_NAV_RALLY_POINT, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                               param1=0.0, param2=0.0, param3=0.0, param4=0.0, x=x, y=y, z=z, autocontinue=0))
    return out


def item_msg(it: MissionItem, mission_type: int) -> object:
    return M.MAVLink_mission_item_int_message(1, 1, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1,
                                              it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type)


def upload_plan(g: Peer, items: list[MissionItem], mission_type: int, seen: list | None = None) -> object:
    """The ground's side of an upload; returns the final MISSION_ACK (every request kept in ``seen``)."""
    g.send(M.MAVLink_mission_count_message(1, 1, len(items), mission_type))
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        m = g.expect(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), end - time.monotonic())
        if seen is not None:
            seen.append(m)
        if m.get_type() == "MISSION_ACK":
            return m
        g.send(item_msg(items[m.seq], mission_type))
    raise AssertionError("upload did not finish")


def download_plan(g: Peer, mission_type: int) -> list:
    g.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
    count = g.expect("MISSION_COUNT", cond=lambda m: m.mission_type == mission_type)
    out = []
    for seq in range(count.count):
        g.send(M.MAVLink_mission_request_int_message(1, 1, seq, mission_type))
        out.append(g.expect("MISSION_ITEM_INT", cond=lambda m, s=seq: m.seq == s))
    g.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, mission_type))
    return out


def fields(m: object) -> tuple:
    return (m.seq, m.command, m.frame, m.param1, m.x, m.y, m.z)  # type: ignore[attr-defined]


def test_fence_and_rally_round_trips_kept_apart_from_the_mission(start_plant):
    g = start_plant().gcs
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    seen: list = []
    ack = upload_plan(g, a_fence(), FENCE, seen)
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, FENCE)
    assert [m.seq for m in seen[:-1]] == list(range(6))
    assert {(m.get_type(), m.mission_type, m.target_system, m.target_component) for m in seen[:-1]} == \
        {("MISSION_REQUEST_INT", FENCE, 255, 190)}
    assert g.expect_text("fence: 6 items accepted")
    ack = upload_plan(g, rally_points(), RALLY)
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, RALLY)

    fence = download_plan(g, FENCE)
    assert [fields(m) for m in fence] == [fields(i) for i in a_fence()]
    assert {m.mission_type for m in fence} == {FENCE}
    rally = download_plan(g, RALLY)
    assert [fields(m) for m in rally] == [fields(i) for i in rally_points()]
    assert {m.mission_type for m in rally} == {RALLY}
    assert [fields(m) for m in download_plan(g, 0)] == [fields(i) for i in hover_items()]  # the mission untouched
    g.send(M.MAVLink_mission_request_int_message(1, 1, 6, FENCE))
    bad = g.expect("MISSION_ACK")
    assert (bad.type, bad.mission_type) == (M.MAV_MISSION_INVALID_SEQUENCE, FENCE)
    # the deprecated float request is answered with the float item, of its type
    g.send(M.MAVLink_mission_request_message(1, 1, 4, FENCE))
    circle = g.expect("MISSION_ITEM", cond=lambda m: m.seq == 4)
    assert (circle.command, circle.param1, circle.mission_type) == (M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 5.0, FENCE)

    g.send(M.MAVLink_mission_clear_all_message(1, 1, FENCE))
    ack = g.expect("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, FENCE)
    assert download_plan(g, FENCE) == []
    assert len(download_plan(g, RALLY)) == 2 and len(download_plan(g, 0)) == 3
    assert upload_plan(g, a_fence(), FENCE).type == M.MAV_MISSION_ACCEPTED
    # a new mission leaves both plans alone, MISSION_CLEAR_ALL of every type clears all three
    assert upload(g, hover_items(z=4.0)) == M.MAV_MISSION_ACCEPTED
    assert len(download_plan(g, FENCE)) == 6 and len(download_plan(g, RALLY)) == 2
    g.send(M.MAVLink_mission_clear_all_message(1, 1, ALL))
    ack = g.expect("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, ALL)
    assert download_plan(g, FENCE) == download_plan(g, RALLY) == download_plan(g, 0) == []
    # count 0 clears too; PX4's dataman holds 64 fence items and 32 rally points
    assert upload_plan(g, rally_points(), RALLY).type == M.MAV_MISSION_ACCEPTED
    g.send(M.MAVLink_mission_count_message(1, 1, 0, RALLY))
    assert g.expect("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert download_plan(g, RALLY) == []
    for kind, n in ((FENCE, 65), (RALLY, 33)):
        g.send(M.MAVLink_mission_count_message(1, 1, n, kind))
        ack = g.expect("MISSION_ACK")
        assert (ack.type, ack.mission_type) == (M.MAV_MISSION_NO_SPACE, kind)


def _with(it: MissionItem, **kw: object) -> MissionItem:
    d = dict(it.__dict__)
    d.update(kw)
    return MissionItem(**d)  # type: ignore[arg-type]


INC = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
EXC = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION


@pytest.mark.parametrize(("kind", "items", "result", "text"), [
    (FENCE, [fence_item(i, INC, 2.0, e, n) for i, (e, n) in enumerate([(-5, -5), (5, 0)])],
     M.MAV_MISSION_INVALID_PARAM1, "fence item 0: vertex count (param1) = 2.0 must be a whole number >= 3"),
    (FENCE, [*square(0, 10.0)[:2], _with(square(0, 10.0)[2], param1=5.0), square(0, 10.0)[3]],
     M.MAV_MISSION_INVALID_PARAM1, "fence item 2: the polygon from item 0 has 4 vertices"),
    (FENCE, [*square(0, 10.0)[:3], _with(square(0, 10.0)[3], command=EXC)],
     M.MAV_MISSION_INVALID_PARAM1, "fence item 3: the polygon from item 0 has 4 vertices of command 5001"),
    (FENCE, square(0, 10.0)[:3], M.MAV_MISSION_INVALID,
     "fence item 0: the polygon has 4 vertices (param1) but the fence ends after 3"),
    (FENCE, [*square(0, 10.0)[:2], fence_item(2, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 30.0, 0, 0)],
     M.MAV_MISSION_INVALID_PARAM1, "fence item 0: the polygon has 4 vertices (param1) but item 2 is not one"),
    (FENCE, [fence_item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0.0, 0, 0)], M.MAV_MISSION_INVALID_PARAM1,
     "fence item 0: radius (param1) = 0.0 m must be a finite number > 0"),
    (FENCE, [fence_item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 30.0, 0, 0, frame=M.MAV_FRAME_LOCAL_NED)],
     M.MAV_MISSION_UNSUPPORTED_FRAME, "fence item 0: frame 1 is not supported"),
    (FENCE, [fence_item(0, M.MAV_CMD_NAV_WAYPOINT, 0.0, 0, 0)], M.MAV_MISSION_UNSUPPORTED,
     "fence item 0: command 16 is not a fence item"),
    (FENCE, [_with(fence_item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 30.0, 0, 0), x=910_000_000)],
     M.MAV_MISSION_INVALID_PARAM5_X, "fence item 0: latitude"),
    (RALLY, [fence_item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 30.0, 0, 0)], M.MAV_MISSION_UNSUPPORTED,
     "rally item 0: command 5003 is not a rally point"),
    (RALLY, [_with(rally_points()[0], seq=0), _with(rally_points()[1], seq=1, z=math.inf)],
     M.MAV_MISSION_INVALID_PARAM7, "rally item 1: altitude inf must be a finite number"),
    (RALLY, [_with(rally_points()[0], frame=M.MAV_FRAME_LOCAL_ENU)], M.MAV_MISSION_UNSUPPORTED_FRAME,
     "rally item 0: frame 4 is not supported"),
])
def test_invalid_plans_refused_naming_the_item_and_the_old_plan_kept(start_plant, kind, items, result, text):
    g = start_plant().gcs
    good = a_fence() if kind == FENCE else rally_points()
    assert upload_plan(g, good, kind).type == M.MAV_MISSION_ACCEPTED
    ack = upload_plan(g, items, kind)
    assert (ack.type, ack.mission_type) == (result, kind)
    severity, said = g.expect_text(f"{'fence' if kind == FENCE else 'rally'} rejected: ")
    assert severity == M.MAV_SEVERITY_WARNING and text in said, said
    assert [fields(m) for m in download_plan(g, kind)] == [fields(i) for i in good]
    assert download_plan(g, 0) == []  # and no mission appeared


def test_partial_upload_times_out_and_the_old_fence_stays(start_plant):
    g = start_plant().gcs
    assert upload_plan(g, a_fence(), FENCE).type == M.MAV_MISSION_ACCEPTED
    new = square(0, 30.0)
    g.send(M.MAVLink_mission_count_message(1, 1, 4, FENCE))
    for seq in (0, 1):
        r = g.expect("MISSION_REQUEST_INT", cond=lambda m, s=seq: m.seq == s)
        assert r.mission_type == FENCE
        g.send(item_msg(new[seq], FENCE))
    g.expect("MISSION_REQUEST_INT", cond=lambda m: m.seq == 2)
    g.send(item_msg(new[3], FENCE))  # out of order: item 2 asked for again at once
    assert g.expect("MISSION_REQUEST_INT").seq == 2
    t0 = time.monotonic()
    ack = g.expect("MISSION_ACK", timeout=10.0)  # then silence: re-requests every 250 ms, cancelled after 5 s
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_OPERATION_CANCELLED, FENCE)
    assert 4.5 <= time.monotonic() - t0 <= 7.0
    assert len(g.find("MISSION_REQUEST_INT", cond=lambda m: m.seq == 2 and m.mission_type == FENCE)) >= 10
    assert g.expect_text("fence upload timed out waiting for item 2")
    assert [fields(m) for m in download_plan(g, FENCE)] == [fields(i) for i in a_fence()]


def test_uploads_of_two_types_at_once_and_the_lost_final_ack(start_plant):
    g = start_plant().gcs
    fence, rally = a_fence(), rally_points()
    g.send(M.MAVLink_mission_count_message(1, 1, len(fence), FENCE))
    g.send(M.MAVLink_mission_count_message(1, 1, len(rally), RALLY))
    acks = {}
    end = time.monotonic() + 10.0
    while len(acks) < 2 and time.monotonic() < end:
        m = g.expect(("MISSION_REQUEST_INT", "MISSION_ACK"), end - time.monotonic())
        if m.get_type() == "MISSION_ACK":
            acks[m.mission_type] = m.type
        else:
            g.send(item_msg((fence if m.mission_type == FENCE else rally)[m.seq], m.mission_type))
    assert acks == {FENCE: M.MAV_MISSION_ACCEPTED, RALLY: M.MAV_MISSION_ACCEPTED}
    g.send(item_msg(rally[-1], RALLY))  # "our ACK was lost": the last item again gets the ACK again
    ack = g.expect("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, RALLY)
    assert len(download_plan(g, FENCE)) == 6 and len(download_plan(g, RALLY)) == 2


def test_geofence_parameters_and_the_sys_status_bits(start_plant):
    g = start_plant().gcs

    def param(name: str) -> float:
        g.send(M.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
        pv = g.expect("PARAM_VALUE", cond=lambda m: m.param_id == name)
        if pv.param_type == M.MAV_PARAM_TYPE_INT32:
            import struct
            return float(struct.unpack("<i", struct.pack("<f", pv.param_value))[0])
        return pv.param_value

    # PX4's defaults: hold on a breach, no distance limits, RTL to the closest of home and rally points
    assert (param("GF_ACTION"), param("GF_MAX_HOR_DIST"), param("GF_MAX_VER_DIST"), param("RTL_TYPE")) == \
        (2.0, 0.0, 0.0, 0.0)
    assert [param(n) for n in ("FLW_TGT_HT", "FLW_TGT_DST", "FLW_TGT_FA", "FLW_TGT_RS", "FLW_TGT_ALT_M",
                               "FLW_TGT_MAX_VEL")] == pytest.approx([8.0, 8.0, 180.0, 0.1, 0.0, 5.0])
    g.send(M.MAVLink_param_set_message(1, 1, b"RTL_TYPE", 2.0, M.MAV_PARAM_TYPE_REAL32))
    assert g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "RTL_TYPE").param_value == 0.0  # unchanged
    assert "RTL_TYPE = 2 is not flown by this vehicle" in g.expect_text("param: RTL_TYPE")[1]

    def bits() -> tuple[int, int, int]:
        g.drain()
        s = g.expect("SYS_STATUS")
        b = M.MAV_SYS_STATUS_GEOFENCE
        return (s.onboard_control_sensors_present & b, s.onboard_control_sensors_enabled & b,
                s.onboard_control_sensors_health & b)

    b = M.MAV_SYS_STATUS_GEOFENCE
    assert bits() == (0, 0, b)  # no fence: not present, not enabled, never breached
    assert upload_plan(g, a_fence(), FENCE).type == M.MAV_MISSION_ACCEPTED
    assert bits() == (b, b, b)  # a fence: present, enabled (GF_ACTION 2), inside
    g.send(M.MAVLink_param_set_message(1, 1, b"GF_ACTION", 0.0, M.MAV_PARAM_TYPE_REAL32))
    g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "GF_ACTION")
    assert bits() == (b, 0, b)  # GF_ACTION 0: present, off
    g.send(M.MAVLink_mission_clear_all_message(1, 1, FENCE))
    g.expect("MISSION_ACK")
    g.send(M.MAVLink_param_set_message(1, 1, b"GF_MAX_HOR_DIST", 50.0, M.MAV_PARAM_TYPE_REAL32))
    g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "GF_MAX_HOR_DIST")
    assert bits() == (b, 0, b)  # a distance limit alone is a fence too
    # an area that does not hold home is ignored, as PX4's navigator ignores it, and said
    far = square(0, 5.0, centre=(40.0, 0.0))
    assert upload_plan(g, far, FENCE).type == M.MAV_MISSION_ACCEPTED
    assert g.expect_text("geofence: inclusion polygon (item 0) does not contain home; ignored")[0] == \
        M.MAV_SEVERITY_CRITICAL


def test_capabilities_claim_fence_and_rally(start_plant):
    g = start_plant().gcs
    assert g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == M.MAV_RESULT_ACCEPTED
    caps = g.expect("AUTOPILOT_VERSION").capabilities
    assert caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE and caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
