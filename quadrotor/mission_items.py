"""The mission items a vehicle takes as PX4 flies them (multicopter), beside the paper's timed missions.

A mission of position items only (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND) whose hold times make its schedule's times
strictly increase is the paper's kind: a *timed* mission (quadrotor.mission, Table 3), flown by the companion
under the reference reading. Any other mission (a speed change, a loiter, an RTL, a camera item, or waypoints
without hold times, as QGroundControl and MAVSDK write them) is flown item by item as PX4's navigator flies it
(sitl_plant/mission_runner.py), through the trajectory generator. Camera, gimbal, servo and trigger items are
accepted and skipped, as PX4 skips them on a vehicle without that device. Anything else is refused with
MAV_MISSION_UNSUPPORTED, naming the item and the command.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from pymavlink.dialects.v20 import common as mav_common

from quadrotor.mission import (
    POSITION_COMMANDS,
    SUPPORTED_FRAMES,
    MissionError,
    MissionItem,
    validate_item,
)

NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME = 16, 17, 18, 19
NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, NAV_DELAY = 20, 21, 22, 93
DO_JUMP, DO_CHANGE_SPEED, DO_SET_HOME, DO_SET_ROI_LOCATION, DO_SET_ROI_NONE = 177, 178, 179, 195, 197
MAV_FRAME_MISSION = 2  # the frame of an item without a position

# Items with a position (lat/lon/alt in a global frame)
POSITIONAL = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF,
              DO_SET_ROI_LOCATION)
FLOWN = {
    NAV_WAYPOINT: "NAV_WAYPOINT", NAV_LOITER_UNLIM: "NAV_LOITER_UNLIM", NAV_LOITER_TURNS: "NAV_LOITER_TURNS",
    NAV_LOITER_TIME: "NAV_LOITER_TIME", NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH", NAV_LAND: "NAV_LAND",
    NAV_TAKEOFF: "NAV_TAKEOFF", NAV_DELAY: "NAV_DELAY", DO_JUMP: "DO_JUMP", DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
    DO_SET_HOME: "DO_SET_HOME", DO_SET_ROI_LOCATION: "DO_SET_ROI_LOCATION", DO_SET_ROI_NONE: "DO_SET_ROI_NONE",
}
# Accepted and skipped: the devices this vehicle does not have (what each needs, for the STATUSTEXT)
SKIPPED = {
    183: ("DO_SET_SERVO", "servo"), 184: ("DO_REPEAT_SERVO", "servo"), 202: ("DO_DIGICAM_CONFIGURE", "camera"),
    203: ("DO_DIGICAM_CONTROL", "camera"), 204: ("DO_MOUNT_CONFIGURE", "gimbal"), 205: ("DO_MOUNT_CONTROL", "gimbal"),
    206: ("DO_SET_CAM_TRIGG_DIST", "camera trigger"), 214: ("DO_SET_CAM_TRIGG_INTERVAL", "camera trigger"),
    530: ("SET_CAMERA_MODE", "camera"), 531: ("SET_CAMERA_ZOOM", "camera"), 532: ("SET_CAMERA_FOCUS", "camera"),
    1000: ("DO_GIMBAL_MANAGER_PITCHYAW", "gimbal"), 1001: ("DO_GIMBAL_MANAGER_CONFIGURE", "gimbal"),
    2000: ("IMAGE_START_CAPTURE", "camera"), 2001: ("IMAGE_STOP_CAPTURE", "camera"),
    2003: ("DO_TRIGGER_CONTROL", "camera trigger"), 2500: ("VIDEO_START_CAPTURE", "camera"),
    2501: ("VIDEO_STOP_CAPTURE", "camera"),
}


def command_name(command: int) -> str:
    if command in FLOWN:
        return FLOWN[command]
    if command in SKIPPED:
        return SKIPPED[command][0]
    try:
        return str(mav_common.enums["MAV_CMD"][command].name).removeprefix("MAV_CMD_")
    except KeyError:
        return "unknown"


def is_timed(items: Sequence[MissionItem]) -> bool:
    """The paper's kind of mission: position items only, each but the last holding for a while (the schedule's
    times strictly increase)."""
    return bool(items) and all(i.command in POSITION_COMMANDS for i in items) and \
        all(i.param1 > 0.0 for i in items[:-1])


def validate_vehicle_item(item: MissionItem) -> None:
    """What the vehicle takes (MissionError naming the item and the field otherwise): the timed mission's
    position items as quadrotor.mission checks them, and PX4's other items."""
    where = f"mission item {item.seq}"
    if item.command in POSITION_COMMANDS:
        validate_item(item)
        return
    if item.command not in FLOWN and item.command not in SKIPPED:
        raise MissionError(f"{where}: command {item.command} ({command_name(item.command)}) is not supported by this "
                           "vehicle")
    if item.command in POSITIONAL:
        if item.frame not in SUPPORTED_FRAMES:
            raise MissionError(f"{where}: frame {item.frame} is not supported for {command_name(item.command)}; "
                               "allowed: 0 GLOBAL, 3 GLOBAL_RELATIVE_ALT, 5 GLOBAL_INT, 6 GLOBAL_RELATIVE_ALT_INT")
        if not math.isfinite(item.z):
            raise MissionError(f"{where}: altitude {item.z!r} must be a finite number")
        if not -900_000_000 <= item.x <= 900_000_000 or not -1_800_000_000 <= item.y <= 1_800_000_000:
            raise MissionError(f"{where}: {item.x * 1e-7!r}, {item.y * 1e-7!r} is not a latitude, longitude")
    if item.command in (NAV_LOITER_TIME, NAV_DELAY) and not (math.isfinite(item.param1) and item.param1 >= 0.0):
        raise MissionError(f"{where}: {command_name(item.command)} time (param1) = {item.param1!r} must be >= 0")
    if item.command == DO_JUMP and not (math.isfinite(item.param1) and item.param1 >= 0
                                        and item.param1 == int(item.param1)):
        raise MissionError(f"{where}: DO_JUMP target (param1) = {item.param1!r} must be an item number")
