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
from quadrotor.geodetic import Home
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
from quadrotor.trajectory import LIM_V_DN, N_TRAJ, TR_POS, TR_VEL, TR_YAW, trajectory_start, trajectory_step
from sitl_plant import navigator as nav
from sitl_plant.failsafe import Failsafe
from sitl_plant.mission_runner import MissionRunner, distance_error
from sitl_plant.mission_server import MissionServer
from sitl_plant.params import LOSS_LAND, Params

# The set-point's descent may exceed MPC_LAND_SPEED by the generator's rounding (a few micrometres per second)
LAND_SPEED_TOLERANCE = 1e-3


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
    home: Home  # the local frame's origin
    period_us: int  # the control period: the generator's step

    def statustext(self, severity: int, text: str, to: Any = None, event: VehicleEvent | None = None) -> None: ...
    def refuse(self, text: str) -> None: ...  # a STATUSTEXT to the request's sender only, rate-limited
    def broadcast(self, msg: Any) -> None: ...
    def announce_state(self) -> None: ...  # a HEARTBEAT on every link now
    def state_moved(self) -> None: ...  # the vehicle was moved outside a step (its encoded state is stale)
    def start_flight(self, mode: int) -> int: ...
    def disarm_landed(self) -> None: ...
    def set_home(self, enu: np.ndarray) -> int: ...


class FlightModes:
    def __init__(self, host: FlightHost) -> None:
        self.host = host
        self.mode = NavState.LOITER
        self.phase: nav.Phase | None = None  # the plant's set-point (None: the timed mission, or its end)
        self.landed_at_us: int | None = None  # touchdown of a landing; auto-disarm COM_DISARM_LAND later
        self.target: Any = None  # POSITION_TARGET_LOCAL_NED of the coming period, or None
        self.traj = np.zeros(N_TRAJ)  # the trajectory generator's set-point (quadrotor.trajectory)
        self._goal = nav.new_goal_vector()
        self._lim = np.zeros(0)
        self.runner: MissionRunner | None = None  # a PX4 mission (not the timed kind) being flown

    def clear(self) -> None:
        """The flight ended."""
        self.phase = None
        self.target = None
        self.landed_at_us = None
        self.runner = None

    def landing(self) -> bool:
        return self.landed_at_us is None and self.phase is not None and self.phase.then == "land"

    def position(self) -> np.ndarray:
        x = self.host.vehicle.x
        return np.array([x[6], x[8], x[10]])

    def yaw(self) -> float:
        return float(self.host.vehicle.x[4])

    def velocity(self) -> np.ndarray:
        x = self.host.vehicle.x
        return np.array([x[7], x[9], x[11]])

    def begin(self, phase: nav.Phase, at_rest: bool = False) -> None:
        """Fly ``phase`` from the vehicle's state now (position, velocity, heading): a command mid-manoeuvre starts
        from where the vehicle is and how it moves. ``at_rest``: from where it is, standing (Hold)."""
        trajectory_start(self.traj, self.host.vehicle.x)
        if at_rest:
            self.traj[TR_VEL:TR_VEL + 3] = 0.0
            self.traj[TR_VEL + 3:TR_VEL + 6] = 0.0  # and no acceleration
            self.traj[TR_YAW + 1] = 0.0
        self.phase = phase
        self._load_goal()

    def _load_goal(self) -> None:
        ph = self.phase
        if ph is None:
            return
        g = ph.goal
        p = self.host.params
        self._lim = nav.envelope(p, g.speed_xy, g.speed_up, g.speed_dn)
        if g.descend:
            self._lim[LIM_V_DN] = p["MPC_LAND_SPEED"]
        nav.goal_vector(g, self._goal)

    def _arrived(self) -> bool:
        """The set-point reached the goal and the vehicle is within the goal's acceptance radius of it."""
        ph = self.phase
        assert ph is not None
        g = ph.goal
        if g.descend:
            return False  # a descent ends at touchdown
        if float(np.linalg.norm(self.traj[TR_POS:TR_POS + 3] - g.pos)) > nav.SETPOINT_ARRIVED_M:
            return False
        accept = self.host.params["NAV_ACC_RAD"] if g.accept_m is None else g.accept_m
        return float(np.linalg.norm(self.position() - g.pos)) <= max(accept, nav.SETPOINT_ARRIVED_M)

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
        t, pos, yaw, vel = self.host.vehicle.t_us, self.position(), self.yaw(), self.velocity()
        if mode == NavState.LOITER:
            # Hold: the position at the command, the set-point standing (PX4's hold position); the law brakes from
            # at most the speed the envelope allowed
            phase = nav.Phase([nav.Goal(pos, yaw)], "hold")
        elif mode == NavState.LAND:
            phase = nav.land(pos, vel, yaw, p)
        elif mode == NavState.RTL:
            home = self.host.geofence.rtl_destination(pos)  # home without rally points
            phase = nav.rtl(pos, yaw, home, home[2] + p["RTL_RETURN_ALT"])
        elif mode == NavState.TAKEOFF:
            alt = p["MIS_TAKEOFF_ALT"] if altitude is None else altitude
            phase = nav.takeoff(pos, yaw, alt, p)
        else:
            k = self.host.missions.current if item < 0 else item
            k = min(max(k, 0), len(self.host.missions.items) - 1)
            self.host.missions.pause()
            self.host.missions.current = k
            if not self.host.missions.timed:
                if self.mode == NavState.MISSION and self.runner is not None and item < 0:
                    return mav.MAV_RESULT_ACCEPTED  # already flying it
                return self.start_px4_mission(k, on_ground=False)
            target = np.array(self.host.missions.point(k))
            if target[2] <= 0.0:
                # an item on the ground (the square's first point) is landed on, never flown into: across at the
                # altitude it is at, then down at MPC_LAND_SPEED to a landing
                phase = nav.Phase([nav.Goal(np.array([target[0], target[1], pos[2]]), yaw),
                                   nav.Goal(target, yaw, descend=True)], "land")
            else:
                # the timed mission resumes at the item's point and heading once the set-point is there
                phase = nav.goto(target, self.host.missions.yaw(k), then="mission", item=k)
        self.runner = None
        self.begin(phase, at_rest=mode == NavState.LOITER)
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
        self.host.missions.pause()
        self.runner = None
        self.begin(nav.goto(target_enu, self.yaw() if yaw is None else yaw))
        self.mode = NavState.LOITER
        self.update_target()
        self.host.announce_state()
        return mav.MAV_RESULT_ACCEPTED

    def update_target(self) -> None:
        """The set-point of the coming period, from the generator (None in the timed mission)."""
        if self.phase is None:
            self.target = None
            return
        tr = self.traj
        x, y, z = nav.ned(tr[TR_POS:TR_POS + 3])
        vx, vy, vz = nav.ned(tr[TR_VEL:TR_VEL + 3])
        mask = (mav.POSITION_TARGET_TYPEMASK_AX_IGNORE | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
                | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
        self.target = mav.MAVLink_position_target_local_ned_message(
            self.host.vehicle.t_us // 1000, mav.MAV_FRAME_LOCAL_NED, mask, x, y, z, vx, vy, vz, 0.0, 0.0, 0.0,
            nav.heading_yaw_ned(float(tr[TR_YAW])), 0.0)

    def navigate(self) -> None:
        """After each period: the generator's next set-point, phase transitions (takeoff done, a leg reached its
        item, the mission's end), touchdown and the auto-disarm after landing."""
        v = self.host.vehicle
        t = v.t_us
        if self.landed_at_us is not None:
            wait = self.host.params["COM_DISARM_LAND"]
            if wait > 0 and t - self.landed_at_us >= round(wait * 1e6):
                self.host.statustext(mav.MAV_SEVERITY_INFO, f"landed: disarmed at t={t * 1e-6:.3f} (COM_DISARM_LAND)")
                self.host.disarm_landed()
            return
        ph = self.phase
        if ph is not None:
            trajectory_step(self.traj, self._goal, self._lim, self.host.period_us * 1e-6)
            if ph.then != "held":
                while not ph.done() and self._arrived():
                    ph.index += 1
                    self._load_goal()
                if ph.done():
                    self._phase_done(ph, t)
            runner = self.runner
            if runner is not None and self.mode == NavState.MISSION:
                runner.step(t)
                self.host.missions.current = runner.current
        elif self.mode == NavState.MISSION and self.host.missions.complete:
            last = self.host.missions.items[-1]
            if last.command == MAV_CMD_NAV_LAND:
                self.begin(nav.land(self.position(), self.velocity(), self.yaw(), self.host.params))
                self.mode = NavState.LAND
            else:
                # the timed mission holds its last point: Hold there, the companion keeps flying the mission's end
                self.mode = NavState.LOITER
            self.host.statustext(mav.MAV_SEVERITY_INFO,
                                 f"mission: complete at t={t * 1e-6:.3f}, {MODE_NAMES[self.mode]}",
                                 event=VehicleEvent.MISSION_COMPLETE)
            self.host.announce_state()
        self.update_target()

    def _phase_done(self, ph: nav.Phase, t: int) -> None:
        if ph.then == "mission":
            self.host.missions.resume(ph.mission_item, t)
            self.phase = None
            self.host.broadcast(self.host.missions.mission_current())  # tells the companion the item it resumes at
            self.host.statustext(mav.MAV_SEVERITY_INFO,
                                 f"mission: resumed at item {ph.mission_item} at t={t * 1e-6:.3f}")
            return
        ph.then = "held"  # Hold: the last goal stays the set-point's target
        if self.mode == NavState.TAKEOFF:
            self.mode = NavState.LOITER  # PX4: Hold once the takeoff altitude is reached
            self.host.announce_state()

    # -- a PX4 mission (sitl_plant/mission_runner.py) ---------------------------------------------------------
    def start_px4_mission(self, item: int, on_ground: bool) -> int:
        """Fly the PX4 mission held from ``item`` (on the ground: the climb first), as PX4's navigator does."""
        h = self.host
        why = distance_error(h.missions.items, h.home, self.position(), h.params)
        if why is not None:
            if on_ground:
                h.refuse(f"mission: refused, {why}")
                return mav.MAV_RESULT_DENIED
            return self._refuse("MISSION", why)
        h.missions.started = True
        h.missions.reached = -1
        self.mode = NavState.MISSION
        self.runner = MissionRunner(self, h.missions.items)
        trajectory_start(self.traj, h.vehicle.x)
        self.runner.start(item, on_ground)
        self.update_target()
        h.statustext(mav.MAV_SEVERITY_INFO, f"mode: MISSION at t={h.vehicle.t_us * 1e-6:.3f}")
        h.announce_state()
        return mav.MAV_RESULT_ACCEPTED

    @property
    def params(self) -> Params:
        return self.host.params

    @property
    def home(self) -> Home:
        return self.host.home

    def fly(self, phase: nav.Phase) -> None:
        """The next leg of a mission: the set-point carries on from where it is (no restart at the vehicle)."""
        self.phase = phase
        self._load_goal()

    def setpoint_position(self) -> np.ndarray:
        return np.array(self.traj[TR_POS:TR_POS + 3])

    def arrived(self) -> bool:
        return self.phase is not None and self.phase.then == "held"

    def statustext(self, severity: int, text: str) -> None:
        self.host.statustext(severity, text)

    def broadcast(self, msg: Any) -> None:
        self.host.broadcast(msg)

    def set_home(self, enu: np.ndarray) -> None:
        self.host.set_home(enu)

    def rtl(self) -> None:
        self.runner = None
        self.set_mode(NavState.RTL)

    def finished(self) -> None:
        h = self.host
        h.missions.reached = len(h.missions.items) - 1
        self.runner = None
        self.mode = NavState.LOITER
        h.statustext(mav.MAV_SEVERITY_INFO, f"mission: complete at t={h.vehicle.t_us * 1e-6:.3f}, LOITER",
                     event=VehicleEvent.MISSION_COMPLETE)
        h.broadcast(h.missions.mission_current())
        h.announce_state()

    def touchdown(self) -> bool:
        """A ground impact under the vehicle's own set-point (any mode's reference, not the timed mission), slow
        enough and with the set-point coming down no faster than MPC_LAND_SPEED: landed (PX4's land detector; at
        rest where it touched down, motors off). Faster, or in the timed mission, it is a crash."""
        v = self.host.vehicle
        ph = self.phase
        if ph is None or v.crash_reason != "ground impact" or self.host.failsafe.active:
            return False
        if abs(v.x[11]) > nav.LANDING_MAX_SPEED_M_S:
            return False
        if -self.traj[TR_VEL + 2] > self.host.params["MPC_LAND_SPEED"] * (1.0 + LAND_SPEED_TOLERANCE):
            return False
        vz = v.x[11]
        v.settle_on_ground()
        self.host.state_moved()
        self.landed_at_us = v.t_us
        if self.mode != NavState.LAND:
            self.mode = NavState.LAND  # what PX4's land detector leaves the vehicle in: landed, disarming
            self.host.announce_state()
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
