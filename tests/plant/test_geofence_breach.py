"""The geofence breach check in flight, with the in-test companion flying the plant's set-points (altitude only): a
GF_MAX_VER_DIST fence crossed on the climb after takeoff, with GF_ACTION hold (PX4's default) and terminate. The
breach is told on every link (STATUSTEXT, the GEOFENCE_BREACH event), shows in SYS_STATUS's GEOFENCE health bit,
and the action runs through the vehicle's own modes. Horizontal fences and RTL to a rally point fly with the real
companion: tests/gcs/test_mavsdk_geofence.py."""

from __future__ import annotations

import math
import struct

import pytest
from plant_flight import fly_targets
from plant_harness import Peer, mavlink

from quadrotor.protocol import VehicleEvent

pytestmark = pytest.mark.processes
M = mavlink
AUTO_LOITER = (4 << 16) | (3 << 24)
BIT = M.MAV_SYS_STATUS_GEOFENCE


def set_param(g: Peer, name: str, value: float) -> None:
    g.send(M.MAVLink_param_set_message(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))
    pv = g.expect("PARAM_VALUE", cond=lambda m: m.param_id == name)
    got = pv.param_value
    if pv.param_type == M.MAV_PARAM_TYPE_INT32:  # PX4's byte-wise integers
        got = struct.unpack("<i", struct.pack("<f", got))[0]
    assert got == pytest.approx(value)


def takeoff(g: Peer) -> None:
    assert g.command(400, 1).result == M.MAV_RESULT_ACCEPTED
    assert g.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result == M.MAV_RESULT_ACCEPTED


def fence_health(g: Peer) -> list[tuple[int, int, int]]:
    return [(s.onboard_control_sensors_present & BIT, s.onboard_control_sensors_enabled & BIT,
             s.onboard_control_sensors_health & BIT) for s in g.find("SYS_STATUS")]


def test_vertical_fence_breach_holds(start_plant):
    p = start_plant()
    g, c = p.gcs, p.comp
    set_param(g, "GF_MAX_VER_DIST", 1.5)  # below MIS_TAKEOFF_ALT 2.5 m: the takeoff's climb crosses it
    takeoff(g)

    def breached(_st: object) -> bool:
        g.poll()
        return VehicleEvent.GEOFENCE_BREACH in g.events()

    fly_targets(c, 2000, stop=breached)
    severity, text = g.expect_text("geofence: breached at t=")
    assert severity == M.MAV_SEVERITY_CRITICAL
    assert "m above home, GF_MAX_VER_DIST 1.5 m; action: hold (GF_ACTION 2)" in text
    z_breach = float(text.split(", ")[1].split(" m above")[0])
    assert 1.5 <= z_breach < 1.52, text  # the first period at or past it, climbing at 1 m/s (4 mm a period)
    after = fly_targets(c, 500)  # 2 s of Hold
    tgt = [t for _, t in after if t is not None]
    assert tgt and all(t.vz == 0.0 and t.vx == 0.0 and t.vy == 0.0 for t in tgt)  # a hold, not the climb
    assert -tgt[-1].z == pytest.approx(z_breach, abs=0.1)  # where the breach caught it
    assert max(-st.lpn.z for st, _ in after) < 1.9
    g.drain()
    assert g.expect("HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1).custom_mode == AUTO_LOITER
    fly_targets(c, 200)  # SYS_STATUS at 2 Hz of simulated time
    g.poll()
    health = fence_health(g)
    assert (BIT, BIT, 0) in health  # present, enabled, breached
    assert (BIT, BIT, BIT) in health[:health.index((BIT, BIT, 0))]  # inside before the climb crossed it
    assert health[-1] == (BIT, BIT, 0)  # and still outside, holding there
    assert g.events().count(VehicleEvent.GEOFENCE_BREACH) == 1  # edge-triggered: once while it stays outside


def test_vertical_fence_breach_terminates(start_plant):
    p = start_plant()
    g, c = p.gcs, p.comp
    set_param(g, "GF_MAX_VER_DIST", 1.5)
    set_param(g, "GF_ACTION", 4)
    takeoff(g)

    def crashed(_st: object) -> bool:
        g.poll()
        return VehicleEvent.CRASH in g.events()

    fly_targets(c, 2000, stop=crashed)
    g.expect_text("crash: ground impact", timeout=10.0)  # the plant falls by itself after the termination
    events = g.events()
    assert events.index(VehicleEvent.GEOFENCE_BREACH) < events.index(VehicleEvent.CRASH)
    assert "action: terminate (GF_ACTION 4)" in g.expect_text("geofence: breached")[1]
    assert g.expect_text("geofence: flight terminated at t=")[0] == M.MAV_SEVERITY_CRITICAL


def test_no_fence_no_breach_on_the_same_climb(start_plant):
    """GF_ACTION 0 (PX4: no breach at all), and the defaults (no limit): the same climb is not a breach."""
    p = start_plant()
    g, c = p.gcs, p.comp
    set_param(g, "GF_MAX_VER_DIST", 1.5)
    set_param(g, "GF_ACTION", 0)
    takeoff(g)
    flown = fly_targets(c, 1500)  # the jerk-limited takeoff (issue 21's envelope) brakes into MIS_TAKEOFF_ALT
    assert max(-st.lpn.z for st, _ in flown) > 2.0
    g.poll()
    assert VehicleEvent.GEOFENCE_BREACH not in g.events()
    health = fence_health(g)
    assert health[-1] == (BIT, 0, BIT) and all(h[2] == BIT for h in health)  # a fence, off, never breached
    assert not [t for _, t in g.texts() if t.startswith("geofence")]
