"""The one place the project imports pymavlink's dialect: MAVLink 2, the dialect module, and the PX4 mode bits the
daemons test.

pymavlink reads ``MAVLINK20`` once, at its first import, and speaks MAVLink 1 without it; set here, before that
import, so any process that imports a dialect through this module speaks MAVLink 2 (the plant, the companion and the
ground station alike; the processes quadftc starts get it in their environment too).

The dialect is ``ardupilotmega`` (a superset of ``common``) for one message only: ``ESC_TELEMETRY_1_TO_4``, the
motors' rpm, which the plant sends and fault detection (law ``aftc``) reads; pymavlink 2.4.50's ``common`` has no
``ESC_STATUS``. Every other message any side sends or reads is in ``common``; the ground station speaks ``common``
alone (``mavutil`` connections with ``dialect="common"``) and names enum values by it.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

# isort: off
# pymavlink only after MAVLINK20: mavutil picks the protocol version once, at its import
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20 import common

# isort: on
from quadrotor.protocol import (
    COMPANION_COMPONENT_ID,
    PX4_AUTO_MISSION,
    PX4_SUB_AUTO_MISSION,
    px4_auto_sub,
)

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
FLYING_MODE = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
LOCKSTEP_FLAG = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP

assert COMPANION_COMPONENT_ID == mavlink.MAV_COMP_ID_ONBOARD_COMPUTER


def px4_mode_is_mission(custom_mode: int) -> bool:
    """Main mode AUTO and sub mode MISSION; the low 16 bits are reserved and ignored."""
    return px4_auto_sub(custom_mode) == PX4_SUB_AUTO_MISSION


__all__ = ["ARMED", "COMPANION_COMPONENT_ID", "FLYING_MODE", "LOCKSTEP_FLAG", "PX4_AUTO_MISSION", "common", "mavlink",
           "mavutil", "px4_mode_is_mission"]
