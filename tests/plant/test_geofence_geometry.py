"""The geofence's geometry and the return destination, in-process against hand-derived answers: point in polygon
(convex, concave, on which side of each edge), circles, the breach reasons, and RTL_TYPE's choice among home and the
rally points."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from mavframe.dialect import mavlink as mav
from quadrotor.geodetic import Home, enu_to_geodetic
from quadrotor.mission import MissionItem
from sitl_plant.geofence import (
    CIRCLE_EXCLUSION,
    CIRCLE_INCLUSION,
    POLYGON_EXCLUSION,
    POLYGON_INCLUSION,
    RALLY_POINT,
    Area,
    FenceChecker,
    PlanError,
    fence_areas,
    item_enu,
)
from sitl_plant.geofence_monitor import GeofenceMonitor
from sitl_plant.params import Params

HOME = Home()


def item(seq: int, command: int, param1: float, e: float, n: float, z: float = 0.0, frame: int = 0) -> MissionItem:
    lat, lon, _ = enu_to_geodetic(e, n, 0.0, HOME)
    return MissionItem(seq=seq, command=command, frame=frame, param1=param1, param2=0.0, param3=0.0, param4=0.0,
                       x=round(lat * 1e7), y=round(lon * 1e7), z=z)


# an L: the square 0..10 x 0..10 without its upper right quarter 5..10 x 5..10
L_SHAPE = [(0, 0), (10, 0), (10, 5), (5, 5), (5, 10), (0, 10)]


def test_concave_polygon_and_circle_membership():
    poly = Area(POLYGON_INCLUSION, 0, np.array(L_SHAPE, dtype=float))
    for e, n, inside in [(2, 2, True), (8, 2, True), (2, 8, True), (8, 8, False), (11, 2, False), (-1, 5, False),
                         (4.9, 9.9, True), (5.1, 9.9, False), (9.9, 4.9, True), (9.9, 5.1, False)]:
        assert poly.contains(e, n) is inside, (e, n)
        assert poly.allows(e, n) is inside
    out = Area(POLYGON_EXCLUSION, 0, np.array(L_SHAPE, dtype=float))
    assert not out.allows(2, 2) and out.allows(8, 8)
    circle = Area(CIRCLE_INCLUSION, 3, np.array([[3.0, 4.0]]), 5.0)
    assert circle.contains(0.01, 0.01) and not circle.contains(0.0, 0.0)  # the origin is exactly 5 m away: outside
    assert circle.contains(3, 8.99) and not circle.contains(3, 9.01)
    keep_out = Area(CIRCLE_EXCLUSION, 4, np.array([[3.0, 4.0]]), 5.0)
    assert keep_out.allows(0.0, 0.0) and not keep_out.allows(3, 4)
    assert (poly.name, keep_out.name) == ("inclusion polygon (item 0)", "exclusion circle (item 4)")


def test_fence_plan_to_areas_in_the_local_frame():
    items = [item(i, POLYGON_INCLUSION, 6.0, e, n) for i, (e, n) in enumerate(L_SHAPE)]
    items.append(item(6, CIRCLE_EXCLUSION, 2.5, 7.0, 2.0))
    checker = FenceChecker()
    for it in items:
        checker.add(it)
    checker.finish()
    poly, circle = fence_areas(tuple(items), HOME)
    # 1e-7 degrees is 1.1 cm north and 0.75 cm east here: the vertices within half a step
    assert poly.points == pytest.approx(np.array(L_SHAPE, dtype=float), abs=0.006)
    assert circle.points[0] == pytest.approx([7.0, 2.0], abs=0.006) and circle.radius == 2.5
    # relative altitudes about the origin, absolute ones as they are
    rel = item(0, RALLY_POINT, 0.0, 1.0, 2.0, z=5.0, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    amsl = item(0, RALLY_POINT, 0.0, 1.0, 2.0, z=HOME.alt_m + 5.0, frame=mav.MAV_FRAME_GLOBAL_INT)
    assert item_enu(rel, HOME) == pytest.approx([1.0, 2.0, 5.0], abs=0.006)
    assert item_enu(amsl, HOME) == pytest.approx(item_enu(rel, HOME), abs=1e-6)


def test_fence_checker_counts_vertices_per_polygon():
    c = FenceChecker()
    for k in range(3):
        c.add(item(k, POLYGON_INCLUSION, 3.0, k, k * k))
    for k in range(3, 6):  # a second polygon straight after the first: a new run
        c.add(item(k, POLYGON_EXCLUSION, 3.0, k, 0))
    c.finish()
    c = FenceChecker()
    c.add(item(0, POLYGON_INCLUSION, 3.0, 0, 0))
    with pytest.raises(PlanError) as e:
        c.finish()
    assert e.value.result == mav.MAV_MISSION_INVALID
    assert str(e.value) == "fence item 0: the polygon has 3 vertices (param1) but the fence ends after 1"
    c = FenceChecker()
    with pytest.raises(PlanError) as e:
        c.add(item(0, POLYGON_INCLUSION, 3.5, 0, 0))
    assert e.value.result == mav.MAV_MISSION_INVALID_PARAM1


def monitor(**params: float) -> tuple[GeofenceMonitor, SimpleNamespace]:
    p = Params()
    for k, v in params.items():
        p.set(k, v)
    host = SimpleNamespace(params=p, home=HOME, home_enu=np.zeros(3))
    return GeofenceMonitor(host, SimpleNamespace()), host  # type: ignore[arg-type]


def test_breach_reasons_at_the_limits():
    m, host = monitor(GF_MAX_HOR_DIST=3.0, GF_MAX_VER_DIST=10.0)
    assert m.violation(np.array([2.99, 0.0, 2.0])) is None
    assert m.violation(np.array([3.0, 0.0, 2.0])) == "3.00 m from home, GF_MAX_HOR_DIST 3 m"  # PX4: dist < max inside
    assert m.violation(np.array([1.8, 2.4, 2.0])) == "3.00 m from home, GF_MAX_HOR_DIST 3 m"  # a 3-4-5 triangle
    assert m.violation(np.array([0.0, 0.0, 10.0])) == "10.00 m above home, GF_MAX_VER_DIST 10 m"
    host.home_enu = np.array([2.0, 0.0, 1.0])  # from home, wherever DO_SET_HOME put it
    assert m.violation(np.array([3.0, 0.0, 10.5])) is None
    host.params.set("GF_MAX_HOR_DIST", 0.0)  # off: the areas alone
    m.areas = [Area(POLYGON_INCLUSION, 0, np.array(L_SHAPE, dtype=float) - 1.0),
               Area(CIRCLE_EXCLUSION, 6, np.array([[1.0, 1.0]]), 0.5)]
    assert m.violation(np.array([3.0, 0.0, 1.0])) is None
    assert m.violation(np.array([4.5, 4.5, 1.0])) == "outside the inclusion polygon (item 0)"
    assert m.violation(np.array([1.2, 1.0, 1.0])) == "inside the exclusion circle (item 6)"


@pytest.mark.parametrize(("rtl_type", "pos", "want"), [
    (0, (9.0, 0.0), (10.0, 0.0, 0.0)),  # the rally point is closer than home
    (0, (1.0, 0.0), (0.0, 0.0, 0.0)),  # home is closer
    (0, (-3.0, 8.0), (-4.0, 9.0, 3.0)),  # the closest of two rally points
    (1, (1.0, 0.0), (10.0, 0.0, 0.0)),  # a rally point, even when home is closer
    (5, (1.0, 0.0), (10.0, 0.0, 0.0)),
    (3, (1.0, 0.0), (0.0, 0.0, 0.0)),
])
def test_rtl_destination_as_rtl_type_says(rtl_type, pos, want):
    m, _ = monitor(RTL_TYPE=rtl_type)
    assert m.rtl_destination(np.array([*pos, 2.0])) == pytest.approx([0.0, 0.0, 0.0])  # no rally points: home
    m.rally_enu = [np.array([10.0, 0.0, 0.0]), np.array([-4.0, 9.0, 3.0])]
    assert m.rtl_destination(np.array([*pos, 2.0])) == pytest.approx(want)


def test_areas_without_home_or_without_the_vehicle_in_the_air_are_ignored():
    """PX4's navigator at a fence update: an area that does not contain home is dropped; in the air with an action
    set, so is one that does not contain the vehicle."""
    said: list[str] = []
    state = np.zeros(12)
    state[6], state[8] = 30.0, 0.0  # the vehicle 30 m east of home
    vehicle = SimpleNamespace(estimate=lambda: state, crashed=False, taken_off=False)
    host = SimpleNamespace(params=Params(), home=HOME, home_enu=np.zeros(3), vehicle=vehicle, running=False,
                           statustext=lambda severity, text, **kw: said.append(text))
    around_home = [item(i, POLYGON_INCLUSION, 4.0, e, n) for i, (e, n) in enumerate([(-10, -10), (10, -10),
                                                                                    (10, 10), (-10, 10)])]
    far_circle = item(4, CIRCLE_INCLUSION, 5.0, 30.0, 0.0)  # holds the vehicle, not home
    big_circle = item(5, CIRCLE_INCLUSION, 50.0, 0.0, 0.0)  # holds both
    plans = SimpleNamespace(fence=(*around_home, far_circle, big_circle), rally=())
    m = GeofenceMonitor(host, plans)  # type: ignore[arg-type]
    m.plans_changed(mav.MAV_MISSION_TYPE_FENCE)
    assert [a.first_seq for a in m.areas] == [0, 5]
    assert said == ["geofence: inclusion circle (item 4) does not contain home; ignored"]
    said.clear()
    host.running, vehicle.taken_off = True, True  # the same plan uploaded in flight, 30 m east
    m.plans_changed(mav.MAV_MISSION_TYPE_FENCE)
    assert [a.first_seq for a in m.areas] == [5]
    assert said == ["geofence: inclusion polygon (item 0) does not contain the vehicle's position; ignored",
                    "geofence: inclusion circle (item 4) does not contain home; ignored"]
    host.params.set("GF_ACTION", 0)  # no action: PX4 keeps what does not hold the vehicle
    m.plans_changed(mav.MAV_MISSION_TYPE_FENCE)
    assert [a.first_seq for a in m.areas] == [0, 5]
