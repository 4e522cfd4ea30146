"""Real MAVSDK-Python 4 against the real plant and companion: geofence upload, download and clear (the geofence plugin),
rally points (mission_raw), follow-me's configuration (the FLW_TGT_* parameters), and a flight that crosses a
GF_MAX_HOR_DIST fence with GF_ACTION return: the vehicle returns to the rally point closer than home and lands there,
and the plant's telemetry log holds the breach in SYS_STATUS's GEOFENCE bits and as the vehicle event. Nothing
quadftc-specific is sent."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from gcs_stack import Stack, first, start_stack
from mavsdk.asyncio.plugins.follow_me import FollowMeAsync
from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.plugins.follow_me import Config as FollowConfig
from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon
from mavsdk.plugins.mission_raw import MissionItem as RawItem
from mavsdk.plugins.telemetry import FlightMode
from pymavlink import mavutil
from test_mavsdk import FLIGHT_TIMEOUT_S, Gcs, run

from quadrotor.geodetic import Home, enu_to_geodetic
from quadrotor.protocol import EVENT_VALUE_NAME, VehicleEvent

pytestmark = pytest.mark.processes
HOME = Home()
BIT = mavutil.mavlink.MAV_SYS_STATUS_GEOFENCE


def latlon(e: float, n: float) -> tuple[float, float]:
    lat, lon, _ = enu_to_geodetic(e, n, 0.0, HOME)
    return lat, lon


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    s = start_stack(tmp_path_factory.mktemp("stack"))
    try:
        yield s
    finally:
        s.close()


def test_mavsdk_geofence_rally_and_follow_me_config(vehicle):
    async def body(g: Gcs) -> None:
        fence = GeofenceAsync(g.system)
        square = Polygon([Point(*latlon(e, n)) for e, n in ((-50, -50), (50, -50), (50, 50), (-50, 50))],
                         FenceType.INCLUSION)
        keep_out = Circle(Point(*latlon(30, 30)), 5.0, FenceType.EXCLUSION)
        await fence.upload_geofence(GeofenceData([square], [keep_out]))  # raises unless SUCCESS
        back = await fence.download_geofence()
        assert len(back.polygons) == 1 and len(back.circles) == 1
        assert back.polygons[0].fence_type == FenceType.INCLUSION
        assert [c for p in back.polygons[0].points for c in (p.latitude_deg, p.longitude_deg)] == \
            pytest.approx([c for p in square.points for c in (p.latitude_deg, p.longitude_deg)], abs=1e-7)
        assert back.circles[0].radius == 5.0 and back.circles[0].fence_type == FenceType.EXCLUSION
        await fence.clear_geofence()
        assert (await fence.download_geofence()).polygons == []

        lat, lon = latlon(2.0, 3.0)
        point = RawItem(0, 6, 5100, 0, 0, 0.0, 0.0, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), 0.0, 2)
        await g.mission.upload_rally_points([point])
        rally = await g.mission.download_rallypoints()
        assert [(r.command, r.x, r.y) for r in rally] == [(5100, point.x, point.y)]

        follow = FollowMeAsync(g.system)
        got = await follow.get_config()  # PX4's defaults, read from the vehicle
        assert (got.follow_height_m, got.follow_distance_m, got.follow_angle_deg) == (8.0, 8.0, 180.0)
        await follow.set_config(FollowConfig(10.0, 6.0, 0.3, FollowConfig.FollowAltitudeMode.TERRAIN, 4.0, 90.0))
        assert await g.param.get_param_float("FLW_TGT_HT") == 10.0
        assert await g.param.get_param_float("FLW_TGT_DST") == 6.0
        assert await g.param.get_param_float("FLW_TGT_FA") == 90.0
        assert await g.param.get_param_float("FLW_TGT_RS") == pytest.approx(0.3)
        assert await g.param.get_param_int("FLW_TGT_ALT_M") == 1
        assert await g.param.get_param_float("FLW_TGT_MAX_VEL") == 4.0

    run(vehicle, body)


def test_horizontal_fence_breach_returns_to_the_rally_point(vehicle):
    rally_en = (2.0, 1.5)  # 2.5 m from home; from where the breach (3 m east) catches the vehicle, 1.5 m away

    async def body(g: Gcs) -> None:
        lat, lon = latlon(*rally_en)
        await g.mission.upload_rally_points(
            [RawItem(0, 6, 5100, 0, 0, 0.0, 0.0, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), 0.0, 2)])
        await g.param.set_param_float("GF_MAX_HOR_DIST", 3.0)
        await g.param.set_param_int("GF_ACTION", 3)  # return
        alt = await g.action.get_takeoff_altitude()
        await g.action.arm()
        await g.action.takeoff()
        await first(g.telemetry.subscribe_position(), lambda p: abs(p.relative_altitude_m - alt) < 0.2,
                    FLIGHT_TIMEOUT_S, "at the takeoff altitude")
        await g.mode(FlightMode.HOLD)
        far_lat, far_lon = latlon(6.0, 0.0)
        # 6 m east, past the fence at 3 m, keeping the heading it has (east: the paper's psi_d = 0)
        await g.action.goto_location(far_lat, far_lon, HOME.alt_m + alt, 90.0)
        await g.mode(FlightMode.RETURN_TO_LAUNCH)
        await g.landed_and_disarmed()
        pos = await g.telemetry.position()
        assert pos.latitude_deg == pytest.approx(lat, abs=3e-6)  # ~0.3 m: landed at the rally point, not home
        assert pos.longitude_deg == pytest.approx(lon, abs=4e-6)
        assert math.hypot(pos.latitude_deg - HOME.lat_deg, (pos.longitude_deg - HOME.lon_deg) * 0.675) > 1.5e-5
        await g.param.set_param_float("GF_MAX_HOR_DIST", 0.0)  # the next test's vehicle has no fence
        await g.param.set_param_int("GF_ACTION", 2)

    run(vehicle, body)
    # the plant's own record of what it sent: the breach in SYS_STATUS and as the event, with its words
    log = mavutil.mavlink_connection(str(vehicle.tmp / "plant.tlog"))
    sys_status, events, texts = [], [], []
    while (m := log.recv_match(type=["SYS_STATUS", "NAMED_VALUE_INT", "STATUSTEXT"])) is not None:
        if (m.get_srcSystem(), m.get_srcComponent()) != (1, 1):
            continue
        if m.get_type() == "SYS_STATUS":
            sys_status.append((m.onboard_control_sensors_present & BIT, m.onboard_control_sensors_enabled & BIT,
                               m.onboard_control_sensors_health & BIT))
        elif m.get_type() == "NAMED_VALUE_INT" and m.name == EVENT_VALUE_NAME:
            events.append(m.value)
        elif m.get_type() == "STATUSTEXT":
            texts.append(m.text)
    assert (BIT, BIT, 0) in sys_status  # present, enabled, breached
    assert (BIT, BIT, BIT) in sys_status[:sys_status.index((BIT, BIT, 0))]  # inside first
    assert VehicleEvent.GEOFENCE_BREACH in events and VehicleEvent.GEOFENCE_CLEARED in events  # out, then back in
    assert VehicleEvent.CRASH not in events
    breach = [t for t in texts if t.startswith("geofence: breached")]
    assert breach, texts
