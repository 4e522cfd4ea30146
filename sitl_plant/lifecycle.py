"""The vehicle's arming state and a flight's life: arm, disarm (forced in the air: the motors cut), a flight's
start (mission time 0), its end (a disarm, a landing, a crash), the companion-loss failsafe's transition, and the
flags of how the last flight ended that ``SYS_STATUS``/``HEARTBEAT`` show until the next one.

It acts on the vehicle through :class:`LifecycleHost` only: the state it starts and stops, the pacing it restarts,
and what it tells the links.
"""

from __future__ import annotations

import logging
import time
from enum import Enum
from typing import Any, Protocol

from mavframe.dialect import mavlink as mav
from quadrotor.geodetic import Home
from quadrotor.physics import Vehicle
from quadrotor.protocol import MODE_NAMES, VehicleEvent
from sitl_plant import navigator as nav
from sitl_plant.clocks import BootClock
from sitl_plant.failsafe import ACTION_NAMES, Failsafe
from sitl_plant.flight_log import FlightLog
from sitl_plant.flight_modes import FlightModes, NavState
from sitl_plant.mission_runner import distance_error
from sitl_plant.mission_server import MissionServer
from sitl_plant.pacing import Lockstep, RealTime, WallSlots
from sitl_plant.param_service import FaultMonitor
from sitl_plant.params import LOSS_HOLD, LOSS_LAND, LOSS_TERMINATE, Params
from sitl_plant.record import Record
from sitl_plant.telemetry import Builders
from sitl_plant.tlog import Tlog

log = logging.getLogger("sitl_plant")


class ArmingState(Enum):
    """Armed or not, flying or not (a flight was started and the vehicle steps)."""

    STANDBY = "standby"  # disarmed on the ground
    ARMED = "armed"  # armed, no flight started (or it ended: a crash, a landing by the failsafe)
    FLYING = "flying"  # armed, a flight started
    FALLING = "falling"  # disarmed in flight (a forced disarm, the terminate failsafe): motors off, stepping on

    @property
    def armed(self) -> bool:
        return self in (ArmingState.ARMED, ArmingState.FLYING)

    @property
    def flying(self) -> bool:
        return self in (ArmingState.FLYING, ArmingState.FALLING)

    @staticmethod
    def of(armed: bool, flying: bool) -> ArmingState:
        if flying:
            return ArmingState.FLYING if armed else ArmingState.FALLING
        return ArmingState.ARMED if armed else ArmingState.STANDBY


class LifecycleHost(Protocol):
    vehicle: Vehicle
    home: Home
    params: Params
    missions: MissionServer
    modes: FlightModes
    failsafe: Failsafe
    faults: FaultMonitor
    builders: Builders
    boot: BootClock
    clock: Lockstep | RealTime
    slots: WallSlots
    record: Record | None
    tlog: Tlog | None
    flight_log: FlightLog | None
    held: list[float]  # the companion's last command, w^2 (what the hold failsafe keeps)
    last_valid: float  # time.monotonic() of the last valid answer (or the last state sent, lockstep)

    def statustext(self, severity: int, text: str, to: Any = None, event: VehicleEvent | None = None) -> None: ...
    def refuse(self, text: str) -> None: ...  # a STATUSTEXT to the request's sender only, rate-limited
    def broadcast(self, msg: Any) -> None: ...
    def to_ground(self, msg: Any, msgid: int) -> None: ...  # to the ground links now (their stream is reset)
    def send_state(self, now: float) -> None: ...
    def restart_pacing(self, now: float) -> None: ...  # a flight starts: no command held, nobody late yet


class Lifecycle:
    def __init__(self, host: LifecycleHost) -> None:
        self.host = host
        self.state = ArmingState.STANDBY
        self.armed_at = 0.0  # wall time of arming (COM_DISARM_PRFLT)
        self.epoch = 0  # flights started so far (a new one restarts mission time)
        # how the last flight ended, shown until the next one starts
        self.terminated = False  # the terminate failsafe (FLIGHT_TERMINATION until re-armed)
        self.landed_by_failsafe = False  # the land failsafe touched down (no EMERGENCY for that ground impact)
        self.companion_lost = False  # the companion-loss failsafe fired (SYS_STATUS CRITICAL, its loops unhealthy)

    @property
    def armed(self) -> bool:
        return self.state.armed

    @property
    def running(self) -> bool:
        return self.state.flying

    def _set(self, armed: bool | None = None, flying: bool | None = None) -> None:
        s = self.state
        self.state = ArmingState.of(s.armed if armed is None else armed, s.flying if flying is None else flying)
        if self.state.armed != s.armed and self.host.flight_log is not None:
            self.host.flight_log.arming_changed(self.state.armed)  # SDLOG_MODE 0: a log from arming to disarming

    def _in_air(self) -> bool:
        v = self.host.vehicle
        return v.taken_off and not v.crashed

    # -- arming ------------------------------------------------------------------------------------------------
    def arm(self) -> int:
        h = self.host
        if h.vehicle.crashed:
            h.refuse("arm: refused, the vehicle has crashed (restart the plant)")
            return mav.MAV_RESULT_DENIED
        if self.state is ArmingState.FALLING:  # disarmed or terminated in the air, still falling
            h.refuse("arm: refused in the air")
            return mav.MAV_RESULT_DENIED
        if not self.armed:
            self._set(armed=True)
            self.armed_at = time.monotonic()
            self.terminated = False
            h.broadcast(h.builders.heartbeat())
            if h.modes.mode == NavState.MISSION and h.missions.items and not self.running:
                return self.start_flight(NavState.MISSION)  # PX4: armed in Mission mode, the mission starts
        return mav.MAV_RESULT_ACCEPTED

    def disarm(self, force: bool = False) -> int:
        h = self.host
        if not self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if self._in_air() and self.running and not force:
            h.refuse("disarm: refused in the air (force with param2 = 21196)")
            return mav.MAV_RESULT_DENIED
        if self._in_air() and self.running:
            # motors off: the vehicle falls under the model's physics until it hits the ground
            self._set(armed=False)
            h.failsafe.trigger(LOSS_TERMINATE, h.vehicle.t_us, h.held, reason="disarm")
            h.clock.stop_waiting()
            h.slots.restart(time.monotonic())
            h.statustext(mav.MAV_SEVERITY_CRITICAL,
                         f"disarm: forced in the air at t={h.vehicle.t_us * 1e-6:.3f}, motors off")
            h.broadcast(h.builders.heartbeat())
            return mav.MAV_RESULT_ACCEPTED
        self.disarm_now()
        return mav.MAV_RESULT_ACCEPTED

    def disarm_now(self) -> None:
        """Disarmed and the flight (if any) ended: on the ground, or after a landing."""
        self._set(armed=False)
        self.end_flight()
        self.host.broadcast(self.host.builders.heartbeat())

    def check_preflight(self, now: float) -> None:
        """COM_DISARM_PRFLT: armed this long without a flight, the vehicle disarms (PX4)."""
        if self.state is ArmingState.ARMED:
            wait = self.host.params["COM_DISARM_PRFLT"]
            if wait > 0 and now - self.armed_at >= wait:
                self.host.statustext(mav.MAV_SEVERITY_INFO,
                                     f"disarmed: no takeoff {wait:g} s after arming (COM_DISARM_PRFLT)")
                self.disarm_now()

    # -- a flight's start and end ------------------------------------------------------------------------------
    def start_mission(self, first_item: int, retransmission: bool = False) -> int:
        """MAV_CMD_MISSION_START: on the ground the timed mission from item 0 at mission time 0; in flight (a second
        start, or after another mode) a new leg to ``first_item`` (-1: the current item), never a restart of
        mission time."""
        h = self.host
        if retransmission and self.running:
            return mav.MAV_RESULT_ACCEPTED  # the ground did not hear our ACK: do not restart the clock
        if self.running and self.armed:
            if first_item >= len(h.missions.items):
                h.refuse(f"mission start: item {first_item} is not in the mission (0-{len(h.missions.items) - 1})")
                return mav.MAV_RESULT_DENIED
            if first_item == -1 and h.modes.mode == NavState.MISSION:
                return mav.MAV_RESULT_ACCEPTED  # already flying it
            if first_item == 0 and h.modes.mode == NavState.MISSION and h.missions.current == 0 \
                    and (h.modes.phase is None or h.modes.runner is not None):
                return mav.MAV_RESULT_ACCEPTED  # already flying it from item 0 (started by arming in Mission mode)
            return h.modes.set_mode(NavState.MISSION, item=first_item)
        if not self.armed:
            h.refuse("mission start: refused, arm first")
            return mav.MAV_RESULT_DENIED
        if not h.missions.items:
            h.refuse("mission start: refused, no mission loaded")
            return mav.MAV_RESULT_DENIED
        if h.vehicle.crashed or h.failsafe.active:
            return mav.MAV_RESULT_DENIED
        if first_item not in (0, -1):
            h.refuse("mission start: the timed mission always starts at item 0")
            return mav.MAV_RESULT_DENIED
        if not h.missions.timed:
            why = distance_error(h.missions.items, h.home, h.modes.position(), h.params)
            if why is not None:
                h.refuse(f"mission start: refused, {why}")
                return mav.MAV_RESULT_DENIED
        return self.start_flight(NavState.MISSION)

    def start_flight(self, mode: int) -> int:
        """The vehicle starts stepping: mission time 0. In AUTO.MISSION the timed mission from item 0; in
        AUTO.TAKEOFF the climb to MIS_TAKEOFF_ALT."""
        h = self.host
        now = time.monotonic()
        modes = h.modes
        modes.mode = NavState(mode)
        self.epoch += 1
        h.vehicle.restart_clock()  # mission time 0, the vehicle as it is
        t0 = h.boot.start_flight()
        h.builders.invalidate()
        self._set(flying=True)
        h.faults.reported = False
        self.landed_by_failsafe = False
        self.companion_lost = False
        h.restart_pacing(now)
        modes.landed_at_us = None
        if h.record is not None:
            h.record.start()
        if h.flight_log is not None:
            h.flight_log.flight_started()
        if mode == NavState.MISSION and not h.missions.timed:
            h.missions.start()
            h.missions.pause()  # not the timed schedule: the plant flies it item by item
            modes.start_px4_mission(0, on_ground=True)
        elif mode == NavState.MISSION:
            modes.phase = None
            modes.runner = None
            h.missions.start()
            for msg in h.missions.progress(0):
                h.broadcast(msg)
        else:
            h.missions.stop()
            modes.begin(nav.takeoff(modes.position(), modes.yaw(), h.params["MIS_TAKEOFF_ALT"], h.params))
        modes.update_target()
        # before any stamp of the flight and before the start's ACK
        h.to_ground(h.builders.flight_t0(t0), mav.MAVLINK_MSG_ID_NAMED_VALUE_INT)
        h.send_state(now)
        h.broadcast(h.builders.heartbeat())
        log.info("flight started in %s (%s)", MODE_NAMES[mode], h.clock.name)
        return mav.MAV_RESULT_ACCEPTED

    def end_flight(self) -> None:
        h = self.host
        self._set(flying=False)
        h.clock.end()
        h.modes.clear()
        h.missions.stop()
        h.failsafe.clear()
        if h.record is not None:
            h.record.end(h.vehicle.t_us, h.vehicle.x.tolist())
            h.record.flush()
        if h.tlog is not None:
            h.tlog.flush()
        if h.flight_log is not None:
            h.flight_log.flush()

    def crashed(self) -> None:
        """The physics reports a crash: the flight ends (a touchdown, if the land failsafe was descending)."""
        h = self.host
        v = h.vehicle
        reason, t = v.crash_reason, v.crash_time_s
        landed = h.failsafe.active and h.failsafe.action == LOSS_LAND and reason == "ground impact"
        self.end_flight()  # flushes the record before anyone hears of the end
        if landed:
            self.landed_by_failsafe = True
            self._set(armed=False)
            h.statustext(mav.MAV_SEVERITY_ALERT,
                         f"{h.failsafe.reason}: touched down at t={t:.3f}, vz {v.x[11]:.2f} m/s; disarmed",
                         event=VehicleEvent.FAILSAFE)
        else:
            h.statustext(mav.MAV_SEVERITY_EMERGENCY, f"crash: {reason} at t={t:.3f}", event=VehicleEvent.CRASH)
            if self.armed:
                # PX4 disarms at once on a crash (its land detector sees the vehicle down); the text says why, not
                # the preflight timeout that would otherwise disarm the wreck later
                self._set(armed=False)
                h.statustext(mav.MAV_SEVERITY_CRITICAL, f"disarmed: crashed ({reason}) at t={t:.3f}")
        h.broadcast(h.builders.heartbeat())

    def terminate(self, reason: str) -> None:
        """Flight termination (GF_ACTION 4, PX4's Terminate): motors off and disarmed at once; the vehicle falls
        under the model's physics until it hits the ground. FLIGHT_TERMINATION until re-armed."""
        h = self.host
        h.failsafe.trigger(LOSS_TERMINATE, h.vehicle.t_us, h.held, reason=reason)
        self.terminated = True
        self._set(armed=False)
        h.clock.stop_waiting()
        h.slots.restart(time.monotonic())
        h.statustext(mav.MAV_SEVERITY_CRITICAL, f"{reason}: flight terminated at t={h.vehicle.t_us * 1e-6:.3f}, "
                     "motors off")
        h.broadcast(h.builders.heartbeat())

    def lose_companion(self, now: float) -> None:
        """No valid answer for COM_OF_LOSS_T: the COM_OBL_ACT failsafe; the vehicle steps by itself from now."""
        h = self.host
        action = int(h.params["COM_OBL_ACT"])
        waited = now - h.last_valid
        h.failsafe.trigger(action, h.vehicle.t_us, h.held)
        self.companion_lost = True
        h.clock.stop_waiting()
        h.slots.restart(now)
        h.statustext(mav.MAV_SEVERITY_CRITICAL,
                     f"failsafe: companion lost ({waited:.2f} s without an answer to the state) at "
                     f"t={h.vehicle.t_us * 1e-6:.3f}; action: {ACTION_NAMES[action]}",
                     event=VehicleEvent.FAILSAFE)
        if action == LOSS_TERMINATE:
            self.terminated = True
            self._set(armed=False)
        h.broadcast(h.builders.sys_status())
        if not h.vehicle.taken_off and action != LOSS_HOLD:
            h.statustext(mav.MAV_SEVERITY_ALERT, "failsafe: on the ground; disarmed", event=VehicleEvent.FAILSAFE)
            self._set(armed=False)
            self.end_flight()
        h.broadcast(h.builders.heartbeat())
