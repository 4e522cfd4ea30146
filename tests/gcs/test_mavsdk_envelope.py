"""Issue 21, items 1 and 2, with stock MAVSDK-Python 4 calls against the real plant and companion (cismc): gotos far
away right after a takeoff complete without a crash, commands interrupt each other mid-manoeuvre, a MAVSDK mission
with speed changes and RTL after it flies and lands, and an item no PX4 multicopter takes is refused by name."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Iterator

import pytest
from gcs_stack import Stack, first, start_stack
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.plugins.mission import MissionItem, MissionPlan
from mavsdk.plugins.mission_raw import MissionItem as RawItem
from mavsdk.plugins.mission_raw import MissionRawError
from mavsdk.plugins.telemetry import FlightMode
from test_mavsdk import Gcs

from quadrotor.geodetic import Home, enu_to_geodetic, geodetic_to_enu
from sitl_plant.params import Params

pytestmark = pytest.mark.processes
P = Params()


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    s = start_stack(tmp_path_factory.mktemp("stack"))
    try:
        s.wait_log("companion", "companion on", 120.0)
        yield s
    finally:
        s.close()


def run(stack: Stack, body, timeout: float = 900.0) -> None:  # type: ignore[no-untyped-def]
    """test_mavsdk.run with room for long flights (a 500 m leg and the way back fly 200 s of vehicle time)."""

    async def main() -> None:
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
            await m.add_any_connection(stack.mavsdk_url)
            system = await m.first_autopilot(timeout_s=30.0)
            assert system is not None, stack.logs()
            await body(Gcs(system))

    try:
        asyncio.run(asyncio.wait_for(main(), timeout))
    except BaseException:
        print(stack.logs())
        raise


def enu_of(pos) -> tuple[float, float, float]:  # type: ignore[no-untyped-def]
    e, n, _ = geodetic_to_enu(pos.latitude_deg, pos.longitude_deg, Home().alt_m, Home())
    return e, n, pos.relative_altitude_m


async def at(g: Gcs, target: tuple[float, float, float], within: float, timeout: float) -> None:
    await first(g.telemetry.subscribe_position(), lambda p: math.dist(enu_of(p), target) < within, timeout,
                f"at {target}")


def no_crash(stack: Stack) -> None:
    log = stack.log("plant")
    assert "crash:" not in log and "failsafe" not in log, log[-3000:]


@pytest.mark.parametrize("east", [-190.0, -500.0])
def test_goto_far_away_right_after_takeoff_reaches_it(vehicle, east):
    """The issue's flow: takeoff, a second later goto_location 190 m (and 500 m) west and 20 m up; it crashed at
    2.5 s. Now the set-point cruises at MPC_XY_CRUISE and the vehicle gets there."""
    h = Home()
    lat, lon, _ = enu_to_geodetic(east, 0.0, 0.0, h)

    async def body(g: Gcs) -> None:
        await g.action.arm()
        await g.action.takeoff()
        await g.mode(FlightMode.TAKEOFF, 10.0)
        await first(g.telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 0.5, 30.0, "climbing")
        await g.action.goto_location(lat, lon, h.alt_m + 20.0, 0.0)
        speeds = []

        async def watch() -> None:
            async for v in g.telemetry.subscribe_velocity_ned():
                speeds.append(math.hypot(v.north_m_s, v.east_m_s))

        w = asyncio.ensure_future(watch())
        await at(g, (east, 0.0, 20.0), 0.5, 600.0)
        w.cancel()
        # the set-point cruises at MPC_XY_CRUISE; the vehicle's own tracking overshoots it (cismc: ~6.5 m/s), never
        # near MPC_XY_VEL_MAX
        assert P["MPC_XY_CRUISE"] * 0.9 < max(speeds) < P["MPC_XY_VEL_MAX"] * 0.75
        await g.action.return_to_launch()  # the same way back, then down to a landing at home
        await g.landed_and_disarmed(600.0)
        e, n, u = enu_of(await g.telemetry.position())
        assert math.hypot(e, n) < 0.3 and abs(u) < 0.1

    run(vehicle, body)
    no_crash(vehicle)


def test_takeoff_goto_rtl_land_interrupt_each_other(vehicle):
    """Each command mid-manoeuvre: a goto during the takeoff climb, RTL while cruising, a goto during the RTL, a
    land during that goto, a hold during the descent, then RTL home and land."""
    h = Home()
    far = enu_to_geodetic(60.0, 40.0, 0.0, h)

    async def body(g: Gcs) -> None:
        await g.action.arm()
        await g.action.takeoff()
        await first(g.telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 1.0, 30.0, "climbing")
        await g.action.goto_location(far[0], far[1], h.alt_m + 8.0, 45.0)
        await first(g.telemetry.subscribe_position(), lambda p: math.hypot(*enu_of(p)[:2]) > 15.0, 60.0, "on its way")
        await g.action.return_to_launch()
        await g.mode(FlightMode.RETURN_TO_LAUNCH, 10.0)
        await first(g.telemetry.subscribe_position(), lambda p: math.hypot(*enu_of(p)[:2]) < 10.0, 300.0, "back")
        await g.action.goto_location(far[0], far[1], h.alt_m + 5.0, float("nan"))
        await first(g.telemetry.subscribe_position(), lambda p: math.hypot(*enu_of(p)[:2]) > 15.0, 60.0, "out again")
        await g.action.land()
        await g.mode(FlightMode.LAND, 10.0)
        await first(g.telemetry.subscribe_position(), lambda p: p.relative_altitude_m < 3.0, 60.0, "descending")
        await g.action.hold()
        await g.mode(FlightMode.HOLD, 10.0)
        await g.action.return_to_launch()
        await g.landed_and_disarmed(300.0)
        e, n, u = enu_of(await g.telemetry.position())
        assert math.hypot(e, n) < 0.3 and abs(u) < 0.1  # home, on the ground

    run(vehicle, body)
    no_crash(vehicle)
    log = vehicle.log("plant")
    assert "landed at t=" in log and "landed: disarmed" in log


def test_mavsdk_mission_with_speed_changes_and_rtl(vehicle):
    """mission.upload_mission: each item carries DO_CHANGE_SPEED, set_return_to_launch_after_mission adds
    NAV_RETURN_TO_LAUNCH; the plant flies the waypoints at each item's speed, reports each reached, returns home
    and lands (PX4's land detector: landed, then disarmed)."""
    h = Home()
    pts = [(20.0, 0.0, 5.0, 8.0), (20.0, 30.0, 8.0, 2.0), (0.0, 30.0, 5.0, 6.0)]
    items = []
    nan = float("nan")
    for e, n, u, v in pts:
        lat, lon, _ = enu_to_geodetic(e, n, 0.0, h)
        items.append(MissionItem(lat, lon, u, v, True, nan, nan, MissionItem.CameraAction.NONE, nan, nan, 1.0, nan,
                                 nan, MissionItem.VehicleAction.NONE))

    async def body(g: Gcs) -> None:
        m = MissionAsync(g.system)
        await m.set_return_to_launch_after_mission(True)
        await m.upload_mission(MissionPlan(items))
        raw = await g.mission.download_mission()
        assert [i.command for i in raw] == [16, 178, 16, 178, 16, 178, 20]
        await g.action.arm()
        await m.start_mission()
        speeds: list[float] = []

        async def watch() -> None:
            async for v in g.telemetry.subscribe_velocity_ned():
                speeds.append(math.hypot(v.north_m_s, v.east_m_s))

        # MAVSDK's speed_m_s is the speed after its item (its DO_CHANGE_SPEED follows the waypoint): 8 m/s on the
        # 30 m leg from item 0 to item 1, 2 m/s on the 20 m leg from item 1 to item 2
        w = asyncio.ensure_future(watch())
        await first(m.subscribe_mission_progress(), lambda p: p.current >= 1, 120.0, "item 0 reached")
        speeds.clear()
        await first(m.subscribe_mission_progress(), lambda p: p.current >= 2, 120.0, "item 1 reached")
        fast = max(speeds)
        speeds.clear()
        await g.mode(FlightMode.RETURN_TO_LAUNCH, 300.0)
        slow = max(speeds[len(speeds) // 3:])  # once the vehicle has slowed from the leg before
        w.cancel()
        assert 6.5 < fast < P["MPC_XY_VEL_MAX"] and slow < 2.0 * 1.35, (fast, slow)
        await g.landed_and_disarmed(300.0)
        e, n, u = enu_of(await g.telemetry.position())
        assert math.hypot(e, n) < 0.3 and abs(u) < 0.1

    run(vehicle, body)
    no_crash(vehicle)
    log = vehicle.log("plant")
    assert "mission: 7 items accepted" in log


def test_an_item_no_multicopter_flies_is_refused_by_name(vehicle):
    async def body(g: Gcs) -> None:
        h = Home()
        wp = RawItem(0, 6, 16, 1, 1, 0.0, 0.0, 0.0, float("nan"), round(h.lat_deg * 1e7), round(h.lon_deg * 1e7),
                     5.0, 0)
        vtol = RawItem(1, 6, 84, 0, 1, 0.0, 0.0, 0.0, float("nan"), round(h.lat_deg * 1e7), round(h.lon_deg * 1e7),
                       5.0, 0)
        with pytest.raises(MissionRawError):
            await MissionRawAsync(g.system).upload_mission([wp, vtol])

    run(vehicle, body)
    assert "mission rejected: mission item 1: command 84 (NAV_VTOL_TAKEOFF) is not supported" in vehicle.log("plant")
