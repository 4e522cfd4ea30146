"""The geofence breach check, each control period of a flight, and the return destination rally points give.

A breach (PX4's ``Geofence::checkPointAgainstAllGeofences``): the horizontal distance from home at or beyond
``GF_MAX_HOR_DIST``, the height above home at or beyond ``GF_MAX_VER_DIST`` (0: that check off), outside any
inclusion area or inside any exclusion area of the fence plan. The position is the vehicle's estimate (what an
autopilot knows). As PX4's failsafe, the action is edge-triggered: on entering the breach the vehicle tells every
link (STATUSTEXT CRITICAL and the ``GEOFENCE_BREACH`` event) and runs ``GF_ACTION`` through the flight modes
(hold, RTL, land) or terminates; back inside it says so (``GEOFENCE_CLEARED``); the mode stays as the action left
it until someone changes it. ``GF_ACTION`` 0 turns breaches off entirely, as PX4 raises no failsafe flag then.

As PX4's navigator does when a fence is loaded, an area that does not contain home is ignored, and so, in the air
with an action set, is one that does not contain the vehicle (each said in a STATUSTEXT).

RTL's destination (``RTL_TYPE``, PX4's values): the closest, horizontally, of home and the rally points (0, and 3
and 6: this vehicle has no mission landing pattern and no battery estimate), the closest rally point else home (1),
the closest rally point, home only when there is none (5). The mission-path returns (2, 4) are not flown here: the
parameter refuses them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from mavframe.dialect import mavlink as mav
from quadrotor.geodetic import Home
from quadrotor.physics import Vehicle
from quadrotor.protocol import VehicleEvent
from sitl_plant.failsafe import Failsafe
from sitl_plant.flight_modes import FlightModes, NavState
from sitl_plant.geofence import Area, PlanError, fence_areas, item_enu
from sitl_plant.mission_server import MissionServer
from sitl_plant.params import Params
from sitl_plant.plan_server import FENCE, PlanServer

if TYPE_CHECKING:
    from sitl_plant.lifecycle import Lifecycle  # it imports the telemetry, which reads this module's bits

GF_NONE, GF_WARN, GF_HOLD, GF_RTL, GF_TERMINATE, GF_LAND = 0, 1, 2, 3, 4, 5
ACTION_NAMES = {GF_NONE: "none", GF_WARN: "warning", GF_HOLD: "hold", GF_RTL: "return", GF_TERMINATE: "terminate",
                GF_LAND: "land"}
RTL_RALLY_ELSE_HOME, RTL_RALLY_ONLY = 1, 5
GEOFENCE_BIT = mav.MAV_SYS_STATUS_GEOFENCE


class GeofenceHost(Protocol):
    vehicle: Vehicle
    params: Params
    home: Home  # the local frame's origin
    home_enu: np.ndarray
    modes: FlightModes
    failsafe: Failsafe
    missions: MissionServer
    life: Lifecycle  # terminate(): motors off and disarmed at once, the vehicle falls
    running: bool
    epoch: int

    def statustext(self, severity: int, text: str, to: Any = None, event: VehicleEvent | None = None) -> None: ...


class GeofenceMonitor:
    def __init__(self, host: GeofenceHost, plans: PlanServer) -> None:
        self.host = host
        self.plans = plans
        self.areas: list[Area] = []
        self.rally_enu: list[np.ndarray] = []
        self.breached = False
        self._epoch = -1

    @classmethod
    def attach(cls, host: GeofenceHost) -> GeofenceMonitor:
        """The plans' server, wired to the mission server (which hands it the fence and rally messages), and the
        monitor that reads them."""
        box: list[GeofenceMonitor] = []
        plans = PlanServer(host.statustext, lambda kind: box[0].plans_changed(kind))
        host.missions.plans = plans
        box.append(cls(host, plans))
        return box[0]

    # -- the plans ---------------------------------------------------------------------------------------------
    def plans_changed(self, kind: int) -> None:
        h = self.host
        if kind != FENCE:
            self.rally_enu = [item_enu(it, h.home) for it in self.plans.rally]
            return
        try:
            areas = fence_areas(self.plans.fence, h.home)
        except PlanError:  # the server checked the plan whole: not reached
            areas = []
        home = h.home_enu
        in_air = h.running and h.vehicle.taken_off and not h.vehicle.crashed
        pos = self._position() if in_air else home  # the estimate only where a step has made it
        kept = []
        for a in areas:
            if not a.allows(float(home[0]), float(home[1])):
                h.statustext(mav.MAV_SEVERITY_CRITICAL, f"geofence: {a.name} does not contain home; ignored")
            elif in_air and h.params["GF_ACTION"] != GF_NONE and not a.allows(float(pos[0]), float(pos[1])):
                h.statustext(mav.MAV_SEVERITY_CRITICAL,
                             f"geofence: {a.name} does not contain the vehicle's position; ignored")
            else:
                kept.append(a)
        self.areas = kept

    @property
    def configured(self) -> bool:
        p = self.host.params
        return bool(self.areas) or p["GF_MAX_HOR_DIST"] > 0.0 or p["GF_MAX_VER_DIST"] > 0.0

    def sys_status_bits(self) -> tuple[int, int, int]:
        """``MAV_SYS_STATUS_GEOFENCE`` in SYS_STATUS's present, enabled and health fields. No fence: not present,
        not enabled, healthy (never breached); a fence: present, enabled while ``GF_ACTION`` acts, unhealthy while
        breached. (ArduPilot's convention, which MAVProxy's fence module and QGroundControl read: PX4 itself reports
        the breach in its health report's failsafe flags, not in this bit.)"""
        if not self.configured:
            return 0, 0, GEOFENCE_BIT
        enabled = GEOFENCE_BIT if self.host.params["GF_ACTION"] != GF_NONE else 0
        return GEOFENCE_BIT, enabled, 0 if (self.breached and enabled) else GEOFENCE_BIT

    # -- the check ---------------------------------------------------------------------------------------------
    def _position(self) -> np.ndarray:
        x = self.host.vehicle.estimate()
        return np.array([x[6], x[8], x[10]])

    def violation(self, pos: np.ndarray) -> str | None:
        """What the position breaks, or None inside the fence."""
        h = self.host
        p = h.params
        home = h.home_enu
        max_hor, max_ver = p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"]
        if max_hor > 0.0:
            d = math.hypot(pos[0] - home[0], pos[1] - home[1])
            if d >= max_hor:
                return f"{d:.2f} m from home, GF_MAX_HOR_DIST {max_hor:g} m"
        if max_ver > 0.0:
            d = float(pos[2] - home[2])
            if d >= max_ver:
                return f"{d:.2f} m above home, GF_MAX_VER_DIST {max_ver:g} m"
        for a in self.areas:
            if not a.allows(float(pos[0]), float(pos[1])):
                return f"{'outside' if a.inclusion else 'inside'} the {a.name}"
        return None

    def check(self) -> None:
        """After a control period of a flight."""
        h = self.host
        if h.epoch != self._epoch:  # a new flight starts inside, whatever the last one did
            self._epoch = h.epoch
            self.breached = False
        action = int(h.params["GF_ACTION"])
        if action == GF_NONE or not self.configured or h.vehicle.crashed:
            self.breached = False
            return
        why = self.violation(self._position())
        t = h.vehicle.t_us * 1e-6
        if why is None:
            if self.breached:
                self.breached = False
                h.statustext(mav.MAV_SEVERITY_INFO, f"geofence: back inside at t={t:.3f}",
                             event=VehicleEvent.GEOFENCE_CLEARED)
            return
        if self.breached:
            return
        self.breached = True
        h.statustext(mav.MAV_SEVERITY_CRITICAL, f"geofence: breached at t={t:.3f}, {why}; action: "
                     f"{ACTION_NAMES[action]} (GF_ACTION {action})", event=VehicleEvent.GEOFENCE_BREACH)
        self._act(action)

    def _act(self, action: int) -> None:
        h = self.host
        if action == GF_TERMINATE:
            h.life.terminate("geofence")
            return
        if action == GF_WARN or h.failsafe.active or not h.vehicle.taken_off:
            return
        modes = h.modes
        if modes.landing():
            return  # already returning or landing (RTL ends in a landing): that goes on
        modes.set_mode({GF_HOLD: NavState.LOITER, GF_RTL: NavState.RTL, GF_LAND: NavState.LAND}[action])

    # -- RTL ---------------------------------------------------------------------------------------------------
    def rtl_destination(self, pos: np.ndarray) -> np.ndarray:
        """Where RTL returns to from ``pos`` (ENU metres): home, or a rally point as RTL_TYPE says."""
        home = self.host.home_enu
        if not self.rally_enu:
            return home
        rtl_type = int(self.host.params["RTL_TYPE"])

        def dist(p: np.ndarray) -> float:
            return math.hypot(p[0] - pos[0], p[1] - pos[1])

        rally = min(self.rally_enu, key=dist)
        if rtl_type in (RTL_RALLY_ELSE_HOME, RTL_RALLY_ONLY):
            return rally
        return rally if dist(rally) < dist(home) else home
