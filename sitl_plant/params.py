"""The plant's parameters (the MAVLink parameter protocol serves these).

Integer parameters travel as PX4's do, ``MAV_PARAM_TYPE_INT32`` byte-wise (mavframe.param_value), the others as
``MAV_PARAM_TYPE_REAL32``. Integer parameters must be set to whole numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadrotor.fault import FAULT_KIND_BY_CODE, Fault
from quadrotor.wind import TURBULENCE_LEVELS, Wind

# COM_OBL_ACT values (the action on companion loss)
LOSS_LAND, LOSS_HOLD, LOSS_TERMINATE = 0, 1, 2
LOSS_ACTIONS = {"land": LOSS_LAND, "hold": LOSS_HOLD, "terminate": LOSS_TERMINATE}
FAULT_KIND_BY_PARAM = FAULT_KIND_BY_CODE
ALL_MOTORS = 5  # SIM_FAULT_MOT: the fault on every motor


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    lo: float
    hi: float
    integer: bool
    doc: str
    refused: tuple[int, ...] = ()  # values inside [lo, hi] this vehicle does not fly (told why on a PARAM_SET)
    why_refused: str = ""


# issue 21's geofence and return (PX4's names, values and defaults: navigator/geofence_params.yaml, rtl_params.yaml)
GEOFENCE_PARAMS: tuple[ParamDef, ...] = (
    ParamDef("GF_ACTION", 2, 0, 5, True, "geofence breach action: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, "
             "5 land (PX4's default 2)"),
    ParamDef("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, False, "largest horizontal distance from home, m; 0 off (PX4)"),
    ParamDef("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, False, "largest height above home, m; 0 off (PX4)"),
    ParamDef("RTL_TYPE", 0, 0, 6, True, "return destination: 0 the closest of home and the rally points, 1 the "
             "closest rally point else home, 3 as 0, 5 rally points only, 6 as 0 (PX4's values; default 0)",
             refused=(2, 4), why_refused="2 and 4 return along the mission's path"),
)
# PX4's follow-target parameters (flight_mode_manager AutoFollowTarget/follow_target_params.yaml), read by the
# follow-me mode; MAVSDK's follow_me.get_config/set_config read and write them. PX4 gives FLW_TGT_HT and
# FLW_TGT_DST no maximum: 10 km here.
FOLLOW_PARAMS: tuple[ParamDef, ...] = (
    ParamDef("FLW_TGT_HT", 8.0, 8.0, 10000.0, False, "follow-me height above the target, m (PX4)"),
    ParamDef("FLW_TGT_DST", 8.0, 1.0, 10000.0, False, "follow-me distance to the target, m (PX4)"),
    ParamDef("FLW_TGT_FA", 180.0, -180.0, 180.0, False, "follow-me angle, degrees clockwise from the target's "
             "course; 180 behind (PX4)"),
    ParamDef("FLW_TGT_RS", 0.1, 0.0, 1.0, False, "follow-me responsiveness to the target's motion; lower is more "
             "responsive (PX4)"),
    ParamDef("FLW_TGT_ALT_M", 0, 0, 2, True, "follow-me altitude: 0 constant above home, 1 above terrain, 2 the "
             "target's (PX4)"),
    ParamDef("FLW_TGT_MAX_VEL", 5.0, 0.0, 20.0, False, "follow-me largest tangential speed about the target, m/s "
             "(PX4)"),
)

PARAM_DEFS: tuple[ParamDef, ...] = (
    ParamDef("SIM_FAULT_MOT", 0, 0, ALL_MOTORS, True, "faulty motor: 0 no fault, 1-4 the motor, 5 all four (the same "
             "fault on each; MAV_CMD_INJECT_FAILURE instance 0)"),
    ParamDef("SIM_FAULT_GAMMA", 0.0, 0.0, 1.0, False, "fault severity gamma: 0 none, 1 motor dead"),
    ParamDef("SIM_FAULT_T", 10.0, 0.0, 1e6, False, "fault onset, seconds of mission time"),
    ParamDef("SIM_FAULT_KIND", 0, 0, 4, True, "0 hard-over (cap (1-gamma) w2max), 1 loss-of-effectiveness, 2 stuck "
             "(at SIM_FAULT_LEVEL), 3 total-loss, 4 intermittent (slots of 0.1 s, half of them on)"),
    ParamDef("COM_OF_LOSS_T", 1.0, 0.05, 60.0, False, "companion loss timeout, s (PX4's COM_OF_LOSS_T)"),
    ParamDef("COM_OBL_ACT", LOSS_LAND, 0, 2, True, "companion loss action: 0 land, 1 hold last command, 2 terminate"),
    # issue 14's world, after the parameters that were there before (their indices stay)
    ParamDef("SIM_FAULT_RAMP", 0.0, 0.0, 1e6, False, "the fault develops linearly over this long from its onset, s"),
    ParamDef("SIM_FAULT_LEVEL", 0.0, 0.0, 1.0, False, "kind stuck: the motor turns at this fraction of w2max"),
    ParamDef("SIM_WIND_SPD", 0.0, 0.0, 50.0, False, "mean wind speed, m/s (as ArduPilot SITL's SIM_WIND_SPD)"),
    ParamDef("SIM_WIND_DIR", 0.0, -360.0, 360.0, False, "where the wind blows from, degrees clockwise from north"),
    ParamDef("SIM_WIND_TURB", 0, 0, 3, True, "Dryden turbulence: 0 none, 1 light, 2 moderate, 3 severe"),
    # issue 12's flight modes and failure injection
    ParamDef("SYS_FAILURE_EN", 0, 0, 1, True, "MAV_CMD_INJECT_FAILURE allowed (PX4's SYS_FAILURE_EN)"),
    ParamDef("COM_DISARM_LAND", 2.0, -1.0, 20.0, False, "auto-disarm this long after landing, s; <= 0 never (PX4)"),
    ParamDef("COM_DISARM_PRFLT", 10.0, -1.0, 60.0, False,
             "auto-disarm this long after arming without taking off, s; <= 0 never (PX4)"),
    ParamDef("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, False, "takeoff altitude above home, m (PX4's default)"),
    ParamDef("RTL_RETURN_ALT", 2.5, 0.0, 150.0, False, "RTL: climb to at least this altitude above home, m"),
    ParamDef("MPC_XY_CRUISE", 5.0, 0.1, 20.0, False, "horizontal speed of the auto modes and mission legs, m/s "
             "(PX4's default)"),
    ParamDef("MPC_TKO_SPEED", 1.5, 0.1, 5.0, False, "takeoff climb speed, m/s (PX4's default)"),
    ParamDef("MPC_Z_V_AUTO_UP", 3.0, 0.1, 8.0, False, "climb speed of the auto modes, m/s (PX4's default)"),
    ParamDef("MPC_LAND_SPEED", 0.7, 0.1, 3.0, False, "landing descent speed, m/s (PX4)"),
    *GEOFENCE_PARAMS,
    *FOLLOW_PARAMS,
    # issue 21's flight envelope (docs/plant.md: each default and where it comes from)
    ParamDef("MPC_XY_VEL_MAX", 12.0, 0.1, 20.0, False, "horizontal speed never exceeded by the auto modes, m/s"),
    ParamDef("MPC_Z_V_AUTO_DN", 1.5, 0.1, 4.0, False, "descent speed of the auto modes, m/s (PX4's default)"),
    ParamDef("MPC_ACC_HOR", 3.0, 0.5, 15.0, False, "horizontal acceleration of the auto modes, m/s^2"),
    ParamDef("MPC_ACC_UP_MAX", 4.0, 0.5, 15.0, False, "upward acceleration of the auto modes, m/s^2"),
    ParamDef("MPC_ACC_DOWN_MAX", 3.0, 0.5, 15.0, False, "downward acceleration of the auto modes, m/s^2"),
    ParamDef("MPC_JERK_AUTO", 4.0, 1.0, 80.0, False, "jerk of the auto modes' trajectories, m/s^3 (PX4's default)"),
    ParamDef("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, False, "tilt the auto modes' acceleration may ask for, degrees"),
    ParamDef("MPC_YAWRAUTO_MAX", 45.0, 5.0, 360.0, False, "heading rate of the auto modes, degrees/s (PX4)"),
    ParamDef("MIS_DIST_1WP", 900.0, 0.0, 10000.0, False, "a mission whose first waypoint is farther from the "
             "vehicle is not started, m; 0: no check (PX4)"),
    ParamDef("MIS_DIST_WPS", 900.0, 0.0, 10000.0, False, "a mission with two waypoints farther apart is not "
             "started, m; 0: no check (PX4)"),
    ParamDef("NAV_ACC_RAD", 2.0, 0.05, 200.0, False, "waypoint acceptance radius, m (an item's param2 > 0 wins)"),
)
_BY_NAME = {p.name: p for p in PARAM_DEFS}


class ParamError(ValueError):
    pass


class Params:
    def __init__(self) -> None:
        self.values: dict[str, float] = {p.name: float(p.default) for p in PARAM_DEFS}

    @staticmethod
    def names() -> list[str]:
        return [p.name for p in PARAM_DEFS]

    def index(self, name: str) -> int:
        return self.names().index(name)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def check(self, name: str, value: float) -> None:
        d = _BY_NAME.get(name)
        if d is None:
            raise ParamError(f"parameter {name!r} is not known; allowed: {', '.join(self.names())}")
        if not (math.isfinite(value) and d.lo <= value <= d.hi):
            raise ParamError(f"{name} = {value!r} is out of range; allowed [{d.lo:g}, {d.hi:g}]")
        if d.integer and value != round(value):
            raise ParamError(f"{name} = {value!r} must be a whole number in [{d.lo:g}, {d.hi:g}]")
        if d.refused and round(value) in d.refused:
            raise ParamError(f"{name} = {value:g} is not flown by this vehicle ({d.why_refused}); allowed: "
                             + ", ".join(str(v) for v in range(int(d.lo), int(d.hi) + 1) if v not in d.refused))

    def set(self, name: str, value: float) -> None:
        self.check(name, value)
        self.values[name] = float(round(value)) if _BY_NAME[name].integer else float(value)

    def faults(self) -> tuple[Fault, ...]:
        """The SIM_FAULT_* fault: one (kind none when SIM_FAULT_MOT is 0), or the same on each motor (5)."""
        motor = int(self.values["SIM_FAULT_MOT"])
        if motor == 0:
            return (Fault(kind="none", motor=1, gamma=0.0, onset_s=self.values["SIM_FAULT_T"]),)
        return tuple(Fault(kind=FAULT_KIND_BY_PARAM[int(self.values["SIM_FAULT_KIND"])], motor=m,
                           gamma=self.values["SIM_FAULT_GAMMA"], onset_s=self.values["SIM_FAULT_T"],
                           ramp_s=self.values["SIM_FAULT_RAMP"], level=self.values["SIM_FAULT_LEVEL"])
                     for m in ((1, 2, 3, 4) if motor == ALL_MOTORS else (motor,)))

    def wind(self, base: Wind) -> Wind:
        """``base`` (the command line's wind) with the SIM_WIND_* parameters' speed, direction and turbulence."""
        return Wind(speed=self.values["SIM_WIND_SPD"], direction_deg=self.values["SIM_WIND_DIR"],
                    turbulence=TURBULENCE_LEVELS[int(self.values["SIM_WIND_TURB"])],
                    turbulence_altitude_m=base.turbulence_altitude_m, gust_speed=base.gust_speed,
                    gust_start_s=base.gust_start_s, gust_duration_s=base.gust_duration_s)
