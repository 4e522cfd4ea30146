"""The uORB topics a quadftc ULog holds: PX4's names, PX4's field names and types, PX4's default logging intervals.

Fields are the subset of each PX4 message (msg/*.msg, PX4 v1.15) that this vehicle has a true value for; a ULog
describes its own formats, so PX4's tools read a subset as they read PX4's own logs (Flight Review, PlotJuggler and
pyulog look fields up by name). Frames and units are PX4's: local NED about the origin (``--home``, PX4's global
origin), body FRD, metres, m/s, radians, rad/s, quaternions (w, x, y, z) from body FRD to NED.

Intervals (ms) are those of PX4's logger (src/modules/logger/logged_topics.cpp, ``add_default_topics``; the ground
truth at the SITL build's intervals); 0 logs every publication. A topic is logged at the first period at or after
its next due time, which then moves on by one interval (never more than one behind), as PX4's uORB
``SubscriptionInterval`` keeps the rate: with a 4 ms control period a 50 ms topic is logged 48 and 52 ms apart in
turn, 50 ms on average.

``sim_fault`` and ``sim_wind`` are our own (docs/records.md): PX4 has no topic for a simulated fault or wind.
"""

from __future__ import annotations

from mavframe.ulog import Topic

U64, U32, U16, U8, F32, F64, BOOL = "uint64_t", "uint32_t", "uint16_t", "uint8_t", "float", "double", "bool"


def _t(name: str, *fields: tuple[str, str]) -> Topic:
    return Topic(name, (("uint64_t", "timestamp"), *fields))


_LOCAL_POSITION = (
    (U64, "timestamp_sample"), (BOOL, "xy_valid"), (BOOL, "z_valid"), (BOOL, "v_xy_valid"), (BOOL, "v_z_valid"),
    (F32, "x"), (F32, "y"), (F32, "z"), (F32, "vx"), (F32, "vy"), (F32, "vz"), (F32, "z_deriv"), (F32, "heading"),
    (BOOL, "xy_global"), (BOOL, "z_global"), (U64, "ref_timestamp"), (F64, "ref_lat"), (F64, "ref_lon"),
    (F32, "ref_alt"), (F32, "dist_bottom"), (BOOL, "dist_bottom_valid"))
_GLOBAL_POSITION = ((U64, "timestamp_sample"), (F64, "lat"), (F64, "lon"), (F32, "alt"), (F32, "terrain_alt"),
                    (BOOL, "terrain_alt_valid"))
_ATTITUDE = ((U64, "timestamp_sample"), (F32 + "[4]", "q"))
_ANGULAR_VELOCITY = ((U64, "timestamp_sample"), (F32 + "[3]", "xyz"))

TOPICS: tuple[Topic, ...] = (
    _t("vehicle_local_position", *_LOCAL_POSITION),
    _t("vehicle_global_position", *_GLOBAL_POSITION),
    _t("vehicle_attitude", *_ATTITUDE),
    _t("vehicle_angular_velocity", *_ANGULAR_VELOCITY),
    _t("vehicle_attitude_setpoint", (F32, "roll_body"), (F32, "pitch_body"), (F32, "yaw_body"),
       (F32 + "[4]", "q_d")),
    _t("vehicle_local_position_setpoint", (F32, "x"), (F32, "y"), (F32, "z"), (F32, "vx"), (F32, "vy"), (F32, "vz"),
       (F32, "yaw")),
    _t("trajectory_setpoint", (F32 + "[3]", "position"), (F32 + "[3]", "velocity"), (F32, "yaw")),
    _t("actuator_motors", (U64, "timestamp_sample"), (U16, "reversible_flags"), (F32 + "[12]", "control")),
    _t("actuator_outputs", (U32, "noutputs"), (F32 + "[16]", "output")),
    _t("vehicle_status", (U64, "armed_time"), (U64, "takeoff_time"), (U8, "arming_state"), (U8, "nav_state"),
       (U8, "failsafe"), (U8, "vehicle_type"), (U8, "system_type"), (U8, "system_id"), (U8, "component_id")),
    _t("vehicle_land_detected", (BOOL, "freefall"), (BOOL, "ground_contact"), (BOOL, "maybe_landed"),
       (BOOL, "landed")),
    _t("failure_detector_status", (BOOL, "fd_roll"), (BOOL, "fd_pitch"), (BOOL, "fd_alt"), (BOOL, "fd_motor"),
       (U16, "motor_failure_mask")),
    _t("vehicle_local_position_groundtruth", *_LOCAL_POSITION),
    _t("vehicle_global_position_groundtruth", *_GLOBAL_POSITION),
    _t("vehicle_attitude_groundtruth", *_ATTITUDE),
    _t("vehicle_angular_velocity_groundtruth", *_ANGULAR_VELOCITY),
    # ours: the simulated fault as the plant applies it, and the wind
    _t("sim_fault", (U64, "timestamp_mission"), (U8, "motor"), (U8, "kind"), (BOOL, "active"), (F32, "gamma"),
       (F32, "onset"), (F32 + "[4]", "w2_cap")),
    _t("sim_wind", (U64, "timestamp_mission"), (F32 + "[3]", "velocity")),
)
BY_NAME = {t.name: t for t in TOPICS}

INTERVAL_MS: dict[str, int] = {
    "vehicle_local_position": 100, "vehicle_global_position": 200, "vehicle_attitude": 50,
    "vehicle_angular_velocity": 20, "vehicle_attitude_setpoint": 50, "vehicle_local_position_setpoint": 100,
    "trajectory_setpoint": 200, "actuator_motors": 100, "actuator_outputs": 100,
    "vehicle_status": 0, "vehicle_land_detected": 0, "failure_detector_status": 100,
    "vehicle_local_position_groundtruth": 20, "vehicle_global_position_groundtruth": 100,
    "vehicle_attitude_groundtruth": 10, "vehicle_angular_velocity_groundtruth": 10,
    "sim_fault": 100, "sim_wind": 100,
}
# Topics logged on each publication (interval 0): published on a change, and at least this often (ms), as PX4's
# commander publishes vehicle_status and its land detector vehicle_land_detected.
REPUBLISH_MS = {"vehicle_status": 500, "vehicle_land_detected": 1000}

# vehicle_status.nav_state (PX4's NAVIGATION_STATE_*) of PX4's AUTO sub modes (quadrotor.protocol's numbers)
NAV_STATE_BY_SUB_MODE = {2: 17, 3: 4, 4: 3, 5: 5, 6: 18}  # takeoff, loiter, mission, rtl, land
NAV_STATE_TERMINATION = 13
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
VEHICLE_TYPE_ROTARY_WING = 1
MAV_TYPE_QUADROTOR = 2
