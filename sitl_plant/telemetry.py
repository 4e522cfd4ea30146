"""The telemetry stream: which messages each link gets, how often, and how each is built from the vehicle.

Rates are in the plant's boot clock (sitl_plant/clocks.py): simulated time while the vehicle steps (so a lockstep
flight at 20x real time sends 20x as many messages per wall second), wall time otherwise.
``MAV_CMD_SET_MESSAGE_INTERVAL`` changes a rate on the link it came from. ``HEARTBEAT`` additionally goes out at
least once per wall second, so a stalled lockstep does not look like a lost vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from mavframe.dialect import mavlink as mav
from quadrotor.esc import esc_rpm
from quadrotor.geodetic import Home, enu_to_geodetic
from quadrotor.physics import Vehicle
from quadrotor.protocol import FLIGHT_T0_NAME, PX4_MAIN_AUTO, px4_custom_mode
from quadrotor.wire import HilFields, encode_hil, encode_standard_into
from sitl_plant.clocks import BootClock
from sitl_plant.mission_server import MissionServer

M = mav
# Default intervals (us). A rate of 0 here means "off unless asked for".
GCS_DEFAULT_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4: 10.0,
    M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 10.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 0.0,
    # PX4 streams home at a low rate too: a ground station whose one request was lost still learns it (MAVSDK's
    # telemetry.home() asks once, when its plugin starts).
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    # FLIGHT_T0 (quadrotor.protocol): where mission time starts on the ground links' boot clock
    M.MAVLINK_MSG_ID_NAMED_VALUE_INT: 1.0,
}
# The companion link gets the same stream (home aside: it flies the mission's own frame); while the vehicle steps
# it also gets the state triple every period.
COMPANION_DEFAULT_HZ: dict[int, float] = dict(GCS_DEFAULT_HZ)
COMPANION_DEFAULT_HZ.update({M.MAVLINK_MSG_ID_ATTITUDE: 10.0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
                             M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 10.0, M.MAVLINK_MSG_ID_HOME_POSITION: 0.0,
                             M.MAVLINK_MSG_ID_NAMED_VALUE_INT: 0.0})
STATE_TRIPLE = (M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)

# Controllers the companion runs: present and enabled; unhealthy while the companion is lost.
CONTROL_SENSORS = (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                   | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                   | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
PLANT_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_GPS
                 | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS)


def interval_us(hz: float) -> int:
    return 0 if hz <= 0 else round(1e6 / hz)


@dataclass
class _Stream:
    msgid: int
    interval_us: int  # 0 = off
    default_us: int
    next_us: float = 0.0


class Streams:
    """The per-link schedule of periodic messages."""

    def __init__(self, defaults_hz: dict[int, float], min_interval_us: int) -> None:
        self.min_interval_us = min_interval_us
        self.streams = {k: _Stream(k, interval_us(v), interval_us(v)) for k, v in defaults_hz.items()}
        self.next_due = 0.0

    def set_interval(self, msgid: int, us: float, now_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, > 0 that interval (>= the control period)."""
        s = self.streams.get(msgid)
        if s is None or not math.isfinite(us) or us < -1:
            return False
        if us == -1:
            s.interval_us = 0
        elif us == 0:
            s.interval_us = s.default_us
        else:
            s.interval_us = max(int(us), self.min_interval_us)
        s.next_us = now_us
        self._recompute()
        return True

    def get_interval(self, msgid: int) -> int | None:
        s = self.streams.get(msgid)
        if s is None:
            return None
        return s.interval_us if s.interval_us > 0 else -1

    def _recompute(self) -> None:
        due = [s.next_us for s in self.streams.values() if s.interval_us > 0]
        self.next_due = min(due) if due else math.inf

    def due(self, now_us: float, skip: tuple[int, ...] = ()) -> list[int]:
        if now_us < self.next_due:
            return []
        out = []
        for s in self.streams.values():
            if s.interval_us > 0 and now_us >= s.next_us:
                s.next_us = max(s.next_us + s.interval_us, now_us - s.interval_us)
                if s.msgid not in skip:
                    out.append(s.msgid)
        self._recompute()
        return out

    def sent(self, msgid: int, now_us: float) -> None:
        """An out-of-schedule send (e.g. the wall-clock heartbeat) restarts that stream's period."""
        s = self.streams.get(msgid)
        if s is not None and s.interval_us > 0:
            s.next_us = now_us + s.interval_us
            self._recompute()


class TelemetrySource(Protocol):
    """What the messages are built from."""

    sysid: int
    vehicle: Vehicle
    home: Home  # the local frame's origin
    home_enu: np.ndarray  # home in the local frame
    armed: bool
    companion_lost: bool
    epoch: int  # flights started so far
    missions: MissionServer
    boot: BootClock
    geofence: Any  # sitl_plant/geofence_monitor.GeofenceMonitor: sys_status_bits()

    def px4_mode(self) -> tuple[int, int]: ...
    def system_status(self) -> int: ...
    def landed_state(self) -> int: ...
    def link_stats_total(self) -> tuple[int, int]: ...


class Builders:
    """Message builders. Time fields carry the stamp given: mission time on the companion's link, boot time on the
    ground's (sitl_plant/clocks.py)."""

    def __init__(self, ap: TelemetrySource) -> None:
        self.ap = ap
        self._cache_key: tuple[int, int] = (-1, -1)
        self._std_buf = np.empty(12)
        self._std: list[float] = [0.0] * 12
        self._hil: HilFields | None = None
        self._x_finite = np.zeros(12)  # the last finite state encoded
        # each builder takes the time stamp of the link it is for (Autopilot.time_us); most ignore it
        self.by_id: dict[int, Callable[[int], Any]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: lambda _t: self.heartbeat(),
            M.MAVLINK_MSG_ID_SYS_STATUS: lambda _t: self.sys_status(),
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda _t: self.extended_sys_state(),
            M.MAVLINK_MSG_ID_MISSION_CURRENT: lambda _t: self.ap.missions.mission_current(),
            M.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4: lambda _t: self.esc_telemetry(),
            M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self.actuator_output_status,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: self.hil_state_quaternion,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda _t: self.autopilot_version(),
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_NAMED_VALUE_INT: self.flight_t0,
        }

    def build(self, msgid: int, t_us: int) -> Any | None:
        """The message ``msgid`` stamped ``t_us``; None if there is nothing to say yet."""
        return self.by_id[msgid](t_us)

    def fields(self) -> tuple[list[float], HilFields]:
        """The current state encoded once per period and shared by the state triple and the stream.

        A vehicle that crashed to a non-finite state is shown as it last was while finite (where it crashed, as
        far as anyone can tell): a crash is a state of the vehicle, and its telemetry must still be packable."""
        key = (self.ap.epoch, self.ap.vehicle.step_index)
        if key != self._cache_key:
            x = self.ap.vehicle.estimate()  # what an autopilot publishes: its estimate (quadrotor.estimate)
            if np.isfinite(x).all():
                self._x_finite[:] = x
            else:
                x = self._x_finite
            encode_standard_into(x, self._std_buf)
            self._std = self._std_buf.tolist()
            self._hil = encode_hil(x, self.ap.home)
            self._cache_key = key
        return self._std, self._hil

    def invalidate(self) -> None:
        self._cache_key = (-1, -1)

    def heartbeat(self) -> Any:
        ap = self.ap
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        main, sub = ap.px4_mode()
        if main == PX4_MAIN_AUTO:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, px4_custom_mode(main, sub),
                                           ap.system_status(), 3)

    def sys_status(self) -> Any:
        ap = self.ap
        # the geofence bits: without a fence not present, not enabled and healthy (MAVProxy's fence module says
        # "fence breach" on the first SYS_STATUS whose GEOFENCE health bit is clear); sitl_plant/geofence_monitor.py
        fence_present, fence_enabled, fence_health = ap.geofence.sys_status_bits()
        present = PLANT_SENSORS | CONTROL_SENSORS | fence_present
        enabled = PLANT_SENSORS | CONTROL_SENSORS | fence_enabled
        health = PLANT_SENSORS | fence_health | (0 if ap.companion_lost else CONTROL_SENSORS)
        st = ap.link_stats_total()
        drop = 0 if st[0] == 0 else min(10000, round(10000 * st[1] / max(1, st[0] + st[1])))
        return M.MAVLink_sys_status_message(present, enabled, health, 0, 16800, -1, -1, drop,
                                            min(65535, st[1]), 0, 0, 0, 0)

    def attitude(self, t_us: int) -> Any:
        s, _ = self.fields()
        return M.MAVLink_attitude_message(t_us // 1000, *s[0:6])

    def local_position_ned(self, t_us: int) -> Any:
        s, _ = self.fields()
        return M.MAVLink_local_position_ned_message(t_us // 1000, *s[6:12])

    def home_geodetic(self) -> tuple[float, float, float]:
        e, n, u = (float(v) for v in self.ap.home_enu)
        if e == n == u == 0.0:
            h = self.ap.home
            return h.lat_deg, h.lon_deg, h.alt_m  # exactly the origin, as given
        return enu_to_geodetic(e, n, u, self.ap.home)

    def home_position(self, t_us: int) -> Any:
        """Home, where RTL returns: geodetic, and in the local frame (x, y, z NED about the origin)."""
        lat, lon, alt = self.home_geodetic()
        e, n, u = (float(v) for v in self.ap.home_enu)
        return M.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0)),
                                               n, e, -u, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, t_us)

    def global_position_int(self, t_us: int) -> Any:
        s, h = self.fields()
        x = self._x_finite
        hdg = round(math.degrees(s[2]) * 100.0) % 36000
        return M.MAVLink_global_position_int_message(t_us // 1000, h.lat, h.lon, h.alt,
                                                     int(round((x[10] - self.ap.home_enu[2]) * 1000.0)), h.vx, h.vy,
                                                     h.vz, hdg)

    def hil_state_quaternion(self, t_us: int) -> Any:
        _, h = self.fields()
        return M.MAVLink_hil_state_quaternion_message(t_us, list(h.attitude_quaternion), h.rollspeed,
                                                      h.pitchspeed, h.yawspeed, h.lat, h.lon, h.alt, h.vx, h.vy,
                                                      h.vz, 0, 0, 0, 0, 0)

    def flight_t0(self, t_us: int) -> Any | None:
        """NAMED_VALUE_INT FLIGHT_T0: the boot time (ms) of the last flight's start, where mission time is 0."""
        t0 = self.ap.boot.flight_t0_ms
        if t0 is None:
            return None
        return M.MAVLink_named_value_int_message(t_us // 1000, FLIGHT_T0_NAME.encode(), t0)

    def extended_sys_state(self) -> Any:
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, self.ap.landed_state())

    def _normalised(self) -> list[float]:
        v = self.ap.vehicle
        return np.nan_to_num(v.w2_applied / v.airframe.w2_max, nan=0.0, posinf=1.0, neginf=0.0).tolist()

    def esc_telemetry(self) -> Any:
        v = self.ap.vehicle
        rpm = [int(esc_rpm(w2)) if math.isfinite(w2) else 0 for w2 in v.w2_applied.tolist()]
        return M.MAVLink_esc_telemetry_1_to_4_message([0] * 4, [0] * 4, [0] * 4, [0] * 4, rpm, [0] * 4)

    def actuator_output_status(self, t_us: int) -> Any:
        return M.MAVLink_actuator_output_status_message(t_us, 4, self._normalised() + [0.0] * 28)

    def servo_output_raw(self, t_us: int) -> Any:
        pwm = [1000 + round(1000.0 * min(1.0, max(0.0, n))) for n in self._normalised()]
        return M.MAVLink_servo_output_raw_message(t_us & 0xFFFFFFFF, 0, *pwm, *([0] * 12))

    def autopilot_version(self) -> Any:
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_FTP
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
        version = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0, FIRMWARE_VERSION_TYPE_OFFICIAL
        uid = 0x51414446_54430000 | self.ap.sysid  # "QADFTC" + sysid: stable per vehicle
        return M.MAVLink_autopilot_version_message(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid,
                                                   [0] * 18)
