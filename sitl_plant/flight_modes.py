"""The vehicle's navigation state: the PX4 flight mode (:class:`NavState`), the set-point phase it flies
(sitl_plant/navigator.py), touchdown and the auto-disarm after a landing.

It talks to the rest of the vehicle through :class:`FlightHost` only: the physics and parameters it reads, the
missions it resumes, and the few things it asks for (start a flight, disarm after landing, tell the links).
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any, Protocol

import numpy as np

from mavframe.dialect import mavlink as mav
from quadrotor.mission import MAV_CMD_NAV_LAND
from quadrotor.physics import Vehicle
from quadrotor.protocol import (
    MODE_NAMES,
    PX4_SUB_AUTO_LAND,
    PX4_SUB_AUTO_LOITER,
    PX4_SUB_AUTO_MISSION,
    PX4_SUB_AUTO_RTL,
    PX4_SUB_AUTO_TAKEOFF,
    VehicleEvent,
)
from sitl_plant import navigator as nav
from sitl_plant.failsafe import Failsafe
from sitl_plant.mission_server import MissionServer
from sitl_plant.params import LOSS_LAND, Params


class NavState(IntEnum):
    """The AUTO sub modes this vehicle has, numbered as PX4's custom mode carries them (quadrotor.protocol)."""

    TAKEOFF = PX4_SUB_AUTO_TAKEOFF
    LOITER = PX4_SUB_AUTO_LOITER
    MISSION = PX4_SUB_AUTO_MISSION
    RTL = PX4_SUB_AUTO_RTL
    LAND = PX4_SUB_AUTO_LAND


class ReturnDestination(Protocol):
    def rtl_destination(self, pos: np.ndarray) -> np.ndarray: ...  # home, or a rally point (RTL_TYPE)


class FlightHost(Protocol):
    vehicle: Vehicle
    params: Params
    missions: MissionServer
    failsafe: Failsafe
    running: bool  # a flight was started and the vehicle steps
    armed: bool
    home_enu: np.ndarray
    geofence: ReturnDestination  # sitl_plant/geofence_monitor.py

    def statustext(self, severity: int, text: str, to: Any = None, event: VehicleEvent | None = None) -> None: ...
    def refuse(self, text: str) -> None: ...  # a STATUSTEXT to the request's sender only, rate-limited
    def broadcast(self, msg: Any) -> None: ...
    def announce_state(self) -> None: ...  # a HEARTBEAT on every link now
    def state_moved(self) -> None: ...  # the vehicle was moved outside a step (its encoded state is stale)
    def start_flight(self, mode: int) -> int: ...
    def disarm_landed(self) -> None: ...


class FlightModes:
    def __init__(self, host: FlightHost) -> None:
        self.host = host
        self.mode = NavState.LOITER
        self.phase: nav.Phase | None = None  # the plant's set-point (None: the timed mission, or its end)
        self.landed_at_us: int | None = None  # touchdown of a landing; auto-disarm COM_DISARM_LAND later
        self.target: Any = None  # POSITION_TARGET_LOCAL_NED of the coming period, or None

    def clear(self) -> None:
        """The flight ended."""
        self.phase = None
        self.target = None
        self.landed_at_us = None

    def landing(self) -> bool:
        return self.landed_at_us is None and self.phase is not None and self.phase.then == "land"

    def position(self) -> np.ndarray:
        x = self.host.vehicle.x
        return np.array([x[6], x[8], x[10]])

    def yaw(self) -> float:
        return float(self.host.vehicle.x[4])

    def _refuse(self, name: str, why: str) -> int:
        self.host.refuse(f"mode {name}: refused, {why}")
        return mav.MAV_RESULT_DENIED

    def set_mode(self, mode: int, item: int = -1, altitude: float | None = None) -> int:
        """Enter an AUTO sub mode (MAV_CMD_DO_SET_MODE, SET_MODE, NAV_TAKEOFF/LAND/RETURN_TO_LAUNCH, MISSION_START)."""
        name = MODE_NAMES.get(mode)
        if name is None:
            return self._refuse(str(mode), "this vehicle has TAKEOFF, LOITER, MISSION, RTL and LAND (all AUTO)")
        if self.host.vehicle.crashed:
            return self._refuse(name, "the vehicle has crashed")
        if self.host.failsafe.active:
            return self._refuse(name, f"{self.host.failsafe.reason} in progress")
        p = self.host.params
        if mode == NavState.MISSION and not self.host.missions.items:
            return self._refuse(name, "no mission loaded")
        if not self.host.running:  # on the ground, not flying
            if mode == NavState.LOITER:
                self.mode = NavState(mode)
            elif mode == NavState.LAND:
                self.mode = NavState(mode)
                if self.host.armed:
                    self.host.statustext(mav.MAV_SEVERITY_INFO, "land: on the ground; disarmed")
                    self.host.disarm_landed()
            elif not self.host.armed:
                if mode != NavState.MISSION:
                    return self._refuse(name, "arm first")
                self.mode = NavState(mode)  # PX4: a mission mode selected on the ground, flown once started
            elif mode == NavState.RTL:
                return self._refuse(name, "on the ground")
            else:
                if mode == NavState.TAKEOFF and altitude is not None:
                    p.values["MIS_TAKEOFF_ALT"] = altitude
                return self.host.start_flight(mode)
            self.host.announce_state()
            return mav.MAV_RESULT_ACCEPTED
        if self.landed_at_us is not None and mode not in (NavState.LAND, NavState.LOITER):
            return self._refuse(name, "landed (disarm, then arm to fly again)")
        t, pos, yaw = self.host.vehicle.t_us, self.position(), self.yaw()
        if mode == NavState.LOITER:
            self.phase = nav.hold(t, pos, yaw)
        elif mode == NavState.LAND:
            self.phase = nav.land(t, pos, yaw, p["MPC_LAND_SPEED"])
        elif mode == NavState.RTL:
            home = self.host.geofence.rtl_destination(pos)  # home without rally points
            self.phase = nav.rtl(t, pos, yaw, home, home[2] + p["RTL_RETURN_ALT"], p["MPC_Z_V_AUTO_UP"],
                                 p["MPC_XY_CRUISE"], p["MPC_LAND_SPEED"])
        elif mode == NavState.TAKEOFF:
            alt = p["MIS_TAKEOFF_ALT"] if altitude is None else altitude
            self.phase = nav.takeoff(t, pos, yaw, alt, p["MPC_TKO_SPEED"])
        else:
            k = self.host.missions.current if item < 0 else item
            k = min(max(k, 0), len(self.host.missions.items) - 1)
            self.host.missions.pause()
            self.host.missions.current = k
            self.phase = nav.goto(t, pos, yaw, np.array(self.host.missions.point(k)), p["MPC_XY_CRUISE"],
                                  then="mission", item=k)
        if mode != NavState.MISSION:
            self.host.missions.pause()
        self.mode = NavState(mode)
        self.update_target()
        self.host.statustext(mav.MAV_SEVERITY_INFO, f"mode: {name} at t={t * 1e-6:.3f}")
        self.host.announce_state()
        return mav.MAV_RESULT_ACCEPTED

    def reposition(self, target_enu: np.ndarray, yaw: float | None) -> int:
        """MAV_CMD_DO_REPOSITION: fly to the point at MPC_XY_CRUISE, then hold (AUTO.LOITER), as PX4."""
        if not self.host.running or self.landed_at_us is not None or self.host.failsafe.active or not self.host.armed:
            return self._refuse("LOITER", "reposition needs the vehicle in the air")
        t = self.host.vehicle.t_us
        self.host.missions.pause()
        self.phase = nav.goto(t, self.position(), self.yaw() if yaw is None else yaw, target_enu,
                              self.host.params["MPC_XY_CRUISE"])
        self.mode = NavState.LOITER
        self.update_target()
        self.host.announce_state()
        return mav.MAV_RESULT_ACCEPTED

    def update_target(self) -> None:
        """The set-point of the coming period, from the phase (None in the timed mission)."""
        ph = self.phase
        if ph is None:
            self.target = None
            return
        pos, vel = ph.setpoint(self.host.vehicle.t_us)
        x, y, z = nav.ned(pos)
        vx, vy, vz = nav.ned(vel)
        mask = (mav.POSITION_TARGET_TYPEMASK_AX_IGNORE | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
                | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
        self.target = mav.MAVLink_position_target_local_ned_message(
            self.host.vehicle.t_us // 1000, mav.MAV_FRAME_LOCAL_NED, mask, x, y, z, vx, vy, vz, 0.0, 0.0, 0.0,
            nav.heading_yaw_ned(ph.yaw), 0.0)

    def navigate(self) -> None:
        """After each period: phase transitions (takeoff done, a mission leg reached its item, the mission's end),
        touchdown and the auto-disarm after landing."""
        v = self.host.vehicle
        t = v.t_us
        ph = self.phase
        if self.landed_at_us is not None:
            wait = self.host.params["COM_DISARM_LAND"]
            if wait > 0 and t - self.landed_at_us >= round(wait * 1e6):
                self.host.statustext(mav.MAV_SEVERITY_INFO, f"landed: disarmed at t={t * 1e-6:.3f} (COM_DISARM_LAND)")
                self.host.disarm_landed()
            return
        if ph is not None and ph.done(t):
            if ph.then == "mission":
                self.host.missions.resume(ph.mission_item, t)
                self.phase = None
                self.host.broadcast(self.host.missions.mission_current())  # tells the companion the item it resumes at
                self.host.statustext(mav.MAV_SEVERITY_INFO,
                                     f"mission: resumed at item {ph.mission_item} at t={t * 1e-6:.3f}")
            elif ph.then == "hold" and self.mode == NavState.TAKEOFF:
                self.mode = NavState.LOITER  # PX4: Hold once the takeoff altitude is reached
                self.host.announce_state()
        elif ph is None and self.mode == NavState.MISSION and self.host.missions.complete:
            last = self.host.missions.items[-1]
            if last.command == MAV_CMD_NAV_LAND:
                self.phase = nav.land(t, self.position(), self.yaw(), self.host.params["MPC_LAND_SPEED"])
                self.mode = NavState.LAND
            else:
                # the timed mission holds its last point: Hold there, the companion keeps flying the mission's end
                self.mode = NavState.LOITER
            self.host.statustext(mav.MAV_SEVERITY_INFO,
                                 f"mission: complete at t={t * 1e-6:.3f}, {MODE_NAMES[self.mode]}",
                                 event=VehicleEvent.MISSION_COMPLETE)
            self.host.announce_state()
        self.update_target()

    def touchdown(self) -> bool:
        """A ground impact while landing, slow enough: landed (at rest where it touched down, motors off)."""
        v = self.host.vehicle
        ph = self.phase
        if ph is None or ph.then != "land" or v.crash_reason != "ground impact" or self.host.failsafe.active:
            return False
        if abs(v.x[11]) > nav.LANDING_MAX_SPEED_M_S:
            return False
        vz = v.x[11]
        v.settle_on_ground()
        self.host.state_moved()
        self.landed_at_us = v.t_us
        self.host.statustext(mav.MAV_SEVERITY_INFO, f"landed at t={v.t_us * 1e-6:.3f}, vz {vz:.2f} m/s")
        return True

    def land(self) -> int:
        """MAV_CMD_NAV_LAND: AUTO.LAND (the companion flies the descent), then auto-disarm after COM_DISARM_LAND."""
        if self.host.failsafe.active and self.host.failsafe.action == LOSS_LAND:
            return mav.MAV_RESULT_ACCEPTED  # already landing
        if self.host.running and not self.host.vehicle.taken_off and self.landed_at_us is None:
            self.host.statustext(mav.MAV_SEVERITY_INFO, "land: on the ground; disarmed")
            self.mode = NavState.LAND
            self.host.disarm_landed()
            return mav.MAV_RESULT_ACCEPTED
        return self.set_mode(NavState.LAND)
