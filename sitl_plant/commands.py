"""``COMMAND_LONG`` / ``COMMAND_INT``, each answered by ``COMMAND_ACK`` to the sender.

Supported: ``MAV_CMD_COMPONENT_ARM_DISARM`` (400; param2 = 21196 forces a disarm in the air),
``MAV_CMD_MISSION_START`` (300), ``MAV_CMD_SET_MESSAGE_INTERVAL`` (511), ``MAV_CMD_GET_MESSAGE_INTERVAL`` (510),
``MAV_CMD_REQUEST_MESSAGE`` (512), ``MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES`` (520),
``MAV_CMD_DO_SET_MISSION_CURRENT`` (224), the flight modes (docs/plant.md, sitl_plant/navigator.py):
``MAV_CMD_DO_SET_MODE`` (176) and the ``SET_MODE`` message with PX4 custom modes (main mode 4 AUTO, sub mode 2
TAKEOFF, 3 LOITER, 4 MISSION, 5 RTL, 6 LAND), ``MAV_CMD_NAV_TAKEOFF`` (22), ``MAV_CMD_NAV_LAND`` (21),
``MAV_CMD_NAV_RETURN_TO_LAUNCH`` (20), ``MAV_CMD_DO_REPOSITION`` (192), ``MAV_CMD_DO_SET_HOME`` (179),
``MAV_CMD_INJECT_FAILURE`` (420). Anything else: ``MAV_RESULT_UNSUPPORTED``.
A requested message follows its ACK.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from mavframe.dialect import mavlink as mav
from quadrotor.airframe import Airframe
from quadrotor.fault import Fault
from quadrotor.geodetic import Home, geodetic_to_enu
from quadrotor.physics import Vehicle
from quadrotor.protocol import (
    FAULT_CODE_BY_KIND,
    FORCE_DISARM_MAGIC,
    PX4_MAIN_AUTO,
    PX4_SUB_AUTO_LAND,
    PX4_SUB_AUTO_MISSION,
    PX4_SUB_AUTO_RTL,
    PX4_SUB_AUTO_TAKEOFF,
    px4_main_sub,
)
from sitl_plant.failsafe import Failsafe
from sitl_plant.flight_modes import FlightModes
from sitl_plant.links import Address, Link
from sitl_plant.mission_server import MissionServer
from sitl_plant.param_service import ParamService
from sitl_plant.params import ALL_MOTORS, Params
from sitl_plant.telemetry import Builders
from sitl_plant.wire_checks import MAX_INTERVAL_ID, message_id


class CommandTarget(Protocol):
    """What the commands act on: the vehicle's state machine (arming, missions, flight modes, home), its
    parameters and fault model, and what is told back (messages built for a link, refusals to the sender)."""

    sysid: int
    compid: int
    home: Home
    home_enu: np.ndarray
    armed: bool
    running: bool
    vehicle: Vehicle
    airframe: Airframe
    params: Params
    param_service: ParamService
    extra_faults: tuple[Fault, ...]
    failsafe: Failsafe
    missions: MissionServer
    modes: FlightModes
    builders: Builders

    def refuse(self, text: str) -> None: ...  # a STATUSTEXT to the command's sender only, rate-limited
    def arm(self) -> int: ...
    def disarm(self, force: bool = False) -> int: ...
    def start_mission(self, first_item: int, retransmission: bool = False) -> int: ...
    def set_home(self, enu: np.ndarray) -> int: ...
    def time_us(self, link: Link) -> int: ...
    def set_message_interval(self, link: Link, msgid: int, us: float) -> bool: ...
    def get_message_interval(self, link: Link, msgid: int) -> int | None: ...


def _params(m: Any) -> tuple[float, ...]:
    if m.get_type() == "COMMAND_INT":
        return (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
    return (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)


def _sender(link: Link, addr: Address, msg: Any) -> Callable[[], None]:
    return lambda: link.send(msg, addr)


class Commands:
    def __init__(self, ap: CommandTarget) -> None:
        self.ap = ap
        self.counts: dict[int, int] = {}

    def handle_set_mode(self, m: Any) -> None:
        """The SET_MODE message (deprecated, no ACK): base_mode with CUSTOM_MODE_ENABLED, PX4 custom_mode."""
        if m.target_system != self.ap.sysid or not m.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return
        main, sub = px4_main_sub(int(m.custom_mode))
        self._set_mode(main, sub)

    def _set_mode(self, main: float, sub: float) -> int:
        ap = self.ap
        if main != PX4_MAIN_AUTO:
            names = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
            what = names.get(int(main), str(main)) if math.isfinite(main) else repr(main)
            ap.refuse(f"mode {what}: refused, this vehicle flies AUTO modes only (no sticks, no offboard)")
            return mav.MAV_RESULT_DENIED
        return ap.modes.set_mode(int(sub) if math.isfinite(sub) else -1)

    def handle(self, m: Any, link: Link, addr: Address) -> None:
        ap = self.ap
        if m.target_system not in (0, ap.sysid) or m.target_component not in (0, ap.compid):
            return
        cmd = m.command
        self.counts[cmd] = self.counts.get(cmd, 0) + 1
        p = _params(m)
        then: Callable[[], None] | None = None
        result = mav.MAV_RESULT_UNSUPPORTED
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                result = ap.arm()
            elif p[0] == 0.0:
                result = ap.disarm(force=(p[1] == FORCE_DISARM_MAGIC))
            else:
                result = mav.MAV_RESULT_DENIED
        elif cmd == mav.MAV_CMD_MISSION_START:
            retransmission = getattr(m, "confirmation", 0) > 0
            if not math.isfinite(p[0]) or p[0] < -1 or p[0] != int(p[0]):
                ap.refuse(f"mission start: first item {p[0]!r} must be a whole number "
                              ">= 0 (or -1: the current one)")
                result = mav.MAV_RESULT_DENIED
            else:
                result = ap.start_mission(int(p[0]), retransmission)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            if not (math.isfinite(p[0]) and int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                ap.refuse("mode: refused, set a PX4 custom mode (param1 with "
                              "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 main mode, param3 sub mode)")
                result = mav.MAV_RESULT_DENIED
            else:
                result = self._set_mode(p[1], p[2])
        elif cmd == mav.MAV_CMD_NAV_TAKEOFF:
            # param7: altitude AMSL (NaN, as MAVSDK sends it: MIS_TAKEOFF_ALT)
            alt = p[6] - ap.home.alt_m if math.isfinite(p[6]) else None
            result = ap.modes.set_mode(PX4_SUB_AUTO_TAKEOFF, altitude=alt)
        elif cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = ap.modes.set_mode(PX4_SUB_AUTO_RTL)
        elif cmd == mav.MAV_CMD_DO_REPOSITION:
            result = self._reposition(m, p)
        elif cmd == mav.MAV_CMD_DO_SET_HOME:
            result = self._set_home(m, p)
        elif cmd == mav.MAV_CMD_INJECT_FAILURE:
            result = self._inject_failure(p)
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid = message_id(p[0])
            ok = msgid is not None and ap.set_message_interval(link, msgid, p[1])
            result = mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED
        elif cmd == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            msgid = message_id(p[0], MAX_INTERVAL_ID)
            if msgid is None:
                result = mav.MAV_RESULT_DENIED
            else:
                us = ap.get_message_interval(link, msgid)
                result = mav.MAV_RESULT_ACCEPTED
                then = _sender(link, addr, mav.MAVLink_message_interval_message(msgid, 0 if us is None else us))
        elif cmd in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            requested = message_id(p[0])
            msgid = mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION if cmd != mav.MAV_CMD_REQUEST_MESSAGE else (
                -1 if requested is None else requested)
            msg = ap.builders.build(msgid, ap.time_us(link)) if msgid in ap.builders.by_id else None
            if msg is None:
                result = mav.MAV_RESULT_DENIED
            else:
                result = mav.MAV_RESULT_ACCEPTED
                then = _sender(link, addr, msg)
        elif cmd == mav.MAV_CMD_NAV_LAND:
            result = ap.modes.land() if ap.running or ap.failsafe.active else ap.modes.set_mode(PX4_SUB_AUTO_LAND)
        elif cmd == mav.MAV_CMD_DO_SET_MISSION_CURRENT:
            if ap.running and ap.armed and ap.modes.mode == PX4_SUB_AUTO_MISSION and math.isfinite(p[0]) \
                    and 0 <= p[0] < len(ap.missions.items):
                result = ap.modes.set_mode(PX4_SUB_AUTO_MISSION, item=int(p[0]))  # a new leg to that item
            else:
                ok = math.isfinite(p[0]) and ap.missions.set_current(int(p[0]))
                result = mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED
        link.send(mav.MAVLink_command_ack_message(cmd, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()), addr)
        if then is not None:
            then()

    def _reposition(self, m: Any, p: tuple[float, ...]) -> int:
        """DO_REPOSITION: lat/lon (COMMAND_INT x, y in 1e-7 degrees; COMMAND_LONG param5/6 in degrees), altitude
        AMSL (param7 / z), yaw param4 in radians (NaN: keep); a NaN position keeps that coordinate."""
        ap = self.ap
        cur = ap.modes.position()
        if m.get_type() == "COMMAND_INT":
            lat = m.x * 1e-7 if m.x != 0 else math.nan
            lon = m.y * 1e-7 if m.y != 0 else math.nan
        else:
            lat, lon = p[4], p[5]
        alt = p[6]
        if math.isfinite(lat) and math.isfinite(lon):
            e, n, _ = geodetic_to_enu(lat, lon, ap.home.alt_m, ap.home)
        else:
            e, n = cur[0], cur[1]
        u = alt - ap.home.alt_m if math.isfinite(alt) else cur[2]
        if not all(math.isfinite(v) for v in (e, n, u)) or u < 0.0 or abs(e) > 1e4 or abs(n) > 1e4:
            ap.refuse("reposition: refused, the point is not a place this vehicle can "
                          "fly to (within 10 km of home, above it)")
            return mav.MAV_RESULT_DENIED
        yaw = None
        if math.isfinite(p[3]):
            y = math.pi / 2.0 - p[3]  # heading (radians, NED) -> ENU yaw
            yaw = math.atan2(math.sin(y), math.cos(y))
        return ap.modes.reposition(np.array([e, n, u]), yaw)

    def _set_home(self, m: Any, p: tuple[float, ...]) -> int:
        """DO_SET_HOME as PX4's commander takes it: param1 = 1 the current position; else latitude/longitude
        (COMMAND_LONG param5/6 in degrees, COMMAND_INT x/y in 1e-7 degrees) and param7/z the altitude AMSL, whatever
        the frame (MAVSDK 4.1 sends GLOBAL_RELATIVE_ALT with an AMSL z); any of them NaN is DENIED."""
        ap = self.ap
        if p[0] == 1.0:
            return ap.set_home(ap.modes.position())
        if m.get_type() == "COMMAND_INT":
            lat, lon = m.x * 1e-7, m.y * 1e-7
        else:
            lat, lon = p[4], p[5]
        alt = p[6]
        e = n = u = math.nan
        if all(math.isfinite(v) for v in (lat, lon, alt)):
            e, n, _ = geodetic_to_enu(lat, lon, ap.home.alt_m, ap.home)
            u = alt - ap.home.alt_m
        if not all(math.isfinite(v) for v in (e, n, u)) or abs(e) > 1e4 or abs(n) > 1e4 or abs(u) > 1e4:
            ap.refuse(f"home: refused, {lat!r}, {lon!r}, {alt!r} is not within 10 km "
                          "of the vehicle's origin (param1 = 1 sets the current position)")
            return mav.MAV_RESULT_DENIED
        return ap.set_home(np.array([e, n, u]))

    def _inject_failure(self, p: tuple[float, ...]) -> int:
        """MAV_CMD_INJECT_FAILURE (PX4's failure injection), motors only, onto the one fault model: the same
        SIM_FAULT_* parameters --fault-motor/--gamma and PARAM_SET set, announced the same way. OFF: hard-over
        gamma 1 (a dead motor); STUCK: held at the speed it turns at now; SLOW: hard-over at SIM_FAULT_GAMMA;
        INTERMITTENT: cutting out in random slots; OK: cleared. Instance 0: all four motors (SIM_FAULT_MOT 5; not
        STUCK, whose one level cannot hold four speeds). Denied until SYS_FAILURE_EN is 1, as PX4."""
        ap = self.ap
        if ap.params["SYS_FAILURE_EN"] != 1:
            ap.refuse("failure injection: refused, SYS_FAILURE_EN is 0")
            return mav.MAV_RESULT_DENIED
        unit, kind, inst = p[0], p[1], p[2]
        if unit != mav.FAILURE_UNIT_SYSTEM_MOTOR:
            ap.refuse(f"failure injection: unit {unit!r} is not simulated; allowed 101 (SYSTEM_MOTOR)")
            return mav.MAV_RESULT_UNSUPPORTED
        if inst not in (0.0, 1.0, 2.0, 3.0, 4.0):
            ap.refuse(f"failure injection: motor instance {inst!r} refused; allowed 1-4, or 0 for all")
            return mav.MAV_RESULT_DENIED
        motor = ALL_MOTORS if inst == 0.0 else int(inst)
        if motor == ALL_MOTORS and kind != mav.FAILURE_TYPE_OK:
            why = None
            if kind == mav.FAILURE_TYPE_STUCK:
                why = "STUCK holds one speed, and the four motors turn at four"
            elif ap.extra_faults:
                why = "the --fault faults beside it leave no room for four more"
            if why is not None:
                ap.refuse(f"failure injection: all motors refused, {why}; inject them one by one")
                return mav.MAV_RESULT_DENIED
        t_now = ap.vehicle.t_us * 1e-6
        v = ap.params.values
        if kind == mav.FAILURE_TYPE_OK:
            if int(v["SIM_FAULT_MOT"]) in (0, motor) or motor == ALL_MOTORS:
                v["SIM_FAULT_MOT"] = 0.0
        elif kind in (mav.FAILURE_TYPE_OFF, mav.FAILURE_TYPE_SLOW, mav.FAILURE_TYPE_STUCK,
                      mav.FAILURE_TYPE_INTERMITTENT):
            gamma = 1.0
            code = FAULT_CODE_BY_KIND["hard-over"]
            if kind == mav.FAILURE_TYPE_SLOW:
                gamma = v["SIM_FAULT_GAMMA"]
                if not 0.0 < gamma <= 1.0:
                    ap.refuse("failure injection: SLOW needs SIM_FAULT_GAMMA in (0, 1] (the cap's gamma)")
                    return mav.MAV_RESULT_DENIED
            elif kind == mav.FAILURE_TYPE_STUCK:
                code = FAULT_CODE_BY_KIND["stuck"]
                v["SIM_FAULT_LEVEL"] = float(ap.vehicle.w2_applied[motor - 1] / ap.airframe.w2_max)
            elif kind == mav.FAILURE_TYPE_INTERMITTENT:
                code = FAULT_CODE_BY_KIND["intermittent"]
            v["SIM_FAULT_KIND"] = float(code)
            v["SIM_FAULT_GAMMA"] = gamma
            v["SIM_FAULT_RAMP"] = 0.0
            v["SIM_FAULT_T"] = t_now
            v["SIM_FAULT_MOT"] = float(motor)
        else:
            ap.refuse(f"failure injection: type {kind!r} is not simulated for motors; allowed 0 OK, 1 OFF, "
                          "2 STUCK, 5 SLOW, 7 INTERMITTENT")
            return mav.MAV_RESULT_UNSUPPORTED
        ap.param_service.fault_changed()
        return mav.MAV_RESULT_ACCEPTED
