"""The numbers the vehicle (sitl_plant), the companion and the ground side must agree on, in one place.

PX4 flight modes as a HEARTBEAT's ``custom_mode`` carries them (PX4's ``px4_custom_mode.h``: main mode in bits
16-23, sub mode in bits 24-31, the low 16 bits reserved), the force-disarm magic of
``MAV_CMD_COMPONENT_ARM_DISARM``, the companion's component id, and the integer code of each fault kind (the
``SIM_FAULT_KIND`` parameter), and the codes of the vehicle's events. Plain integers only: no pymavlink, so the
kernels can import it too.
"""

from __future__ import annotations

import enum

# PX4 main modes (px4_custom_mode.h, PX4_CUSTOM_MAIN_MODE_*)
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
# PX4 AUTO sub modes (PX4_CUSTOM_SUB_MODE_AUTO_*)
PX4_SUB_AUTO_READY, PX4_SUB_AUTO_TAKEOFF, PX4_SUB_AUTO_LOITER, PX4_SUB_AUTO_MISSION = 1, 2, 3, 4
PX4_SUB_AUTO_RTL, PX4_SUB_AUTO_LAND = 5, 6

# The flight modes this vehicle has (all AUTO): name as pymavlink's px4_map / MAVProxy spell it -> sub mode
AUTO_MODES: dict[str, int] = {"TAKEOFF": PX4_SUB_AUTO_TAKEOFF, "LOITER": PX4_SUB_AUTO_LOITER,
                              "MISSION": PX4_SUB_AUTO_MISSION, "RTL": PX4_SUB_AUTO_RTL, "LAND": PX4_SUB_AUTO_LAND}
MODE_NAMES: dict[int, str] = {v: k for k, v in AUTO_MODES.items()}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def px4_auto_sub(custom_mode: int) -> int | None:
    """The AUTO sub mode of a custom_mode, or None when the main mode is not AUTO."""
    main, sub = px4_main_sub(custom_mode)
    return sub if main == PX4_MAIN_AUTO else None


PX4_AUTO_MISSION = px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION)

# MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air (PX4 and ArduPilot)
FORCE_DISARM_MAGIC = 21196

# MAV_COMP_ID_ONBOARD_COMPUTER: the companion's component id
COMPANION_COMPONENT_ID = 191

# SIM_FAULT_KIND, the parameter the vehicle, the companion (inject_fault) and the ground set: code -> fault kind.
# (The kernels' fault vector numbers the kinds by their place in quadrotor.fault.FAULT_KINDS: internal, never sent.)
FAULT_KIND_BY_CODE: dict[int, str] = {0: "hard-over", 1: "loss-of-effectiveness", 2: "stuck", 3: "total-loss",
                                      4: "intermittent"}
FAULT_CODE_BY_KIND: dict[str, int] = {k: c for c, k in FAULT_KIND_BY_CODE.items()}

# NAMED_VALUE_INT the vehicle sends to the ground links at each flight's start and at 1 Hz after it: value = the
# time_boot_ms at which mission time was 0. Ground time stamps run from the vehicle's boot and never go back (as
# PX4's); mission time on the ground is time_boot_ms - value. The companion's link carries mission time itself.
FLIGHT_T0_NAME = "FLIGHT_T0"

# Vehicle events, machine-readable: right after the STATUSTEXT that tells a human, the vehicle sends
# NAMED_VALUE_INT with name EVENT_VALUE_NAME, value = the event's code and time_boot_ms = its time. Receivers match
# the code, never the words (mavframe.vehicle_events pairs the two). Codes are never reused.
EVENT_VALUE_NAME = "EVENT"


class VehicleEvent(enum.IntEnum):
    CRASH = 1  # the vehicle crashed (ground impact, tilt, divergence): the flight is over
    FAILSAFE = 2  # the companion-loss failsafe acted (hold, land, terminate) or disarmed on the ground
    FAULT_ONSET = 3  # the injected motor fault acts from now on
    FAULT_CLEARED = 4
    MISSION_ACCEPTED = 5  # an upload completed: the vehicle holds a new mission
    MISSION_REJECTED = 6
    MISSION_COMPLETE = 7  # the last item is reached
    STORAGE_FAILED = 8  # a record or tlog of the vehicle could not be written on (the flight goes on)
    GEOFENCE_BREACH = 9  # the vehicle left the geofence (GF_ACTION acts)
    GEOFENCE_CLEARED = 10  # back inside the geofence
