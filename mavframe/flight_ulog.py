"""A flight as a ULog: the vehicle's samples, status, texts and parameters under PX4's topics (mavframe.px4_topics).

One writer for every path that makes a ULog: the plant's logger (sitl_plant/flight_log.py), ``quadftc simulate
--ulog`` and ``quadftc export``. The caller asks :meth:`FlightUlog.due` each control period and, only when it says
so, fills a :class:`VehicleSample` and hands it to :meth:`FlightUlog.write`, which logs the topics whose interval has
passed. So a period in which nothing is due costs one comparison, and logging reads the vehicle, never changes it.

States come in the paper's frames (world ENU, body FLU, Euler angles and their rates, the order of
``quadrotor.physics``) and are logged in PX4's (NED, FRD, body rates) through ``quadrotor.wire``'s encoding, the one
the plant's MAVLink telemetry uses: the logged values are the float32 values a ground station receives.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavframe import px4_topics as px4
from mavframe.ulog import UlogWriter
from quadrotor.frames import euler_enu_to_ned, quaternion_from_euler
from quadrotor.geodetic import Home, enu_to_geodetic
from quadrotor.wire import encode_standard_into

SYNC_INTERVAL_US = 1_000_000  # a sync marker and a flush a second (a reader resumes at a sync after a bad stretch)
_TRUTH = ("vehicle_local_position_groundtruth", "vehicle_global_position_groundtruth", "vehicle_attitude_groundtruth",
          "vehicle_angular_velocity_groundtruth")
_SAMPLED = tuple(t.name for t in px4.TOPICS if px4.INTERVAL_MS[t.name] > 0)
_NAN4 = (math.nan,) * 4


@dataclass
class VehicleSample:
    """What a period shows; NaN where the source does not know (a set-point the vehicle was not given)."""

    t_mission_us: int = 0
    x_true: np.ndarray = field(default_factory=lambda: np.zeros(12))  # paper order, ENU/FLU
    x_est: np.ndarray | None = None  # what the vehicle publishes as its estimate (None: the true state)
    ned_est: list[float] | None = None  # or the estimate as its telemetry carried it (ATTITUDE, LOCAL_POSITION_NED)
    w2_cmd: np.ndarray = field(default_factory=lambda: np.zeros(4))  # squared speeds commanded (paper units)
    w2: np.ndarray = field(default_factory=lambda: np.zeros(4))  # applied
    w2_cap: np.ndarray = field(default_factory=lambda: np.zeros(4))  # the motors' caps (the fault's)
    setpoint: np.ndarray = field(default_factory=lambda: np.full(7, np.nan))  # e, n, u, ve, vn, vu, psi (ENU)
    attitude_sp: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # phi_d, theta_d, psi_d (paper)
    wind: np.ndarray = field(default_factory=lambda: np.zeros(3))  # air velocity, ENU, m/s


@dataclass
class Status:
    armed: bool = False
    nav_state: int = 4  # PX4's NAVIGATION_STATE_AUTO_LOITER: Hold on the ground before a flight
    failsafe: bool = False
    landed: bool = True
    maybe_landed: bool = True
    armed_time_us: int = 0
    takeoff_time_us: int = 0


@dataclass
class FaultState:
    motor: int = 0  # 0 none, 1-4, 5 all four (SIM_FAULT_MOT)
    kind: int = 0  # quadrotor.protocol's fault kind code
    gamma: float = 0.0
    onset_s: float = 0.0
    active: bool = False


class FlightUlog:
    """``info``: the info tags (text or int32); ``params``: (name, value, default, is an integer) in index order."""

    def __init__(self, path: str | os.PathLike[str], start_us: int, home: Home, w2_max: float,
                 info: dict[str, str | int], params: Iterable[tuple[str, float, float, bool]], sysid: int = 1,
                 buffer_bytes: int = 1 << 16) -> None:
        self.home, self.w2_max, self.sysid = home, w2_max, sysid
        self.start_us = start_us
        w = self.writer = UlogWriter(path, start_us, buffer_bytes)
        for t in px4.TOPICS:
            w.add_topic(t)
        w.info("ver_data_format", 1, "uint32_t")
        for k, v in info.items():
            w.info(k, v)
        for name, value, default, integer in params:
            w.param(name, value, integer)
            if default != value:
                w.default_param(name, default, integer)
        self.ids = {t.name: w.subscribe(t.name) for t in px4.TOPICS}
        # the periodic topics as parallel lists, fastest first: write() is on the plant's control loop
        names = sorted(_SAMPLED, key=lambda n: px4.INTERVAL_MS[n])
        self._index = {n: i for i, n in enumerate(names)}
        self._order = range(len(names))
        self._every = [px4.INTERVAL_MS[n] * 1000 for n in names]
        self._due_at = [start_us] * len(names)
        self._msg_ids = [self.ids[n] for n in names]
        self._build = [self._builder(n) for n in names]
        self._s = VehicleSample()
        self._t = start_us
        self._truth: list[float] | None = None
        self._est: list[float] | None = None
        self._next = start_us
        self._ref = (True, True, start_us, home.lat_deg, home.lon_deg, home.alt_m)  # xy/z_global, the origin
        self._next_sync = start_us + SYNC_INTERVAL_US
        self.status_now = Status()
        self._status_next = {n: 0 for n in px4.REPUBLISH_MS}
        self._status_due = 0
        self.fault = FaultState()
        self._ned = np.empty(12)
        self._ned_est = np.empty(12)
        self.samples = 0

    # -- the periodic topics ---------------------------------------------------------------------------------
    def restart_schedule(self, t_us: int) -> None:
        """Every periodic topic due at ``t_us`` (a flight's start), then at its intervals from there."""
        self._due_at = [t_us] * len(self._due_at)
        self._next = t_us

    def due(self, t_us: int) -> bool:
        return t_us >= self._next

    def write(self, t_us: int, s: VehicleSample) -> None:
        nxt, every = self._due_at, self._every
        due = [i for i in self._order if t_us >= nxt[i]]
        if not due:
            return
        for i in due:
            n = nxt[i] + every[i]
            nxt[i] = n if n > t_us else t_us + every[i]
        self._next = min(nxt)
        self._s, self._t = s, t_us
        self._truth = self._est = None
        w, ids, build = self.writer, self._msg_ids, self._build
        for i in due:
            w.data(ids[i], build[i]())
        self.samples += 1
        if t_us >= self._next_sync or w.over_limit():
            w.sync()
            w.flush()  # on disk at least once a second of flight: a killed process loses at most that
            self._next_sync = t_us + SYNC_INTERVAL_US
        if t_us >= self._status_due:
            for name, every_ms in px4.REPUBLISH_MS.items():
                if t_us >= self._status_next[name]:
                    self._publish(name, t_us, every_ms)

    def due_any(self, t_us: int, names: tuple[str, ...]) -> bool:
        """Whether one of ``names`` is due at ``t_us`` (a caller fills what only they need, only then)."""
        return any(t_us >= self._due_at[self._index[n]] for n in names)

    # the values of one sample, computed once per write and only if a topic due needs them (Python floats: packing
    # numpy scalars costs twice as much)
    def _truth_ned(self) -> list[float]:
        if self._truth is None:
            encode_standard_into(self._s.x_true, self._ned)
            self._truth = self._ned.tolist()
        return self._truth

    def _est_ned(self) -> list[float]:
        if self._est is None:
            s = self._s
            if s.ned_est is not None:
                self._est = list(s.ned_est)
            else:
                encode_standard_into(s.x_true if s.x_est is None else s.x_est, self._ned_est)
                self._est = self._ned_est.tolist()
        return self._est

    def _builder(self, n: str) -> Callable[[], tuple[object, ...]]:
        truth = n in _TRUTH
        ned = self._truth_ned if truth else self._est_ned
        if n in ("vehicle_local_position", "vehicle_local_position_groundtruth"):
            return lambda: self._local(self._t, ned())
        if n in ("vehicle_global_position", "vehicle_global_position_groundtruth"):
            if truth:
                return lambda: self._global(self._t, self._s.x_true[[8, 6, 10]].tolist())
            return lambda: self._global(self._t, (lambda e: (e[7], e[6], -e[8]))(ned()))
        if n == "vehicle_attitude_groundtruth":  # the truth's quaternion from the float64 angles
            def attitude_truth() -> tuple[object, ...]:
                x = self._s.x_true
                return (self._t, self._t, *_quaternion(*euler_enu_to_ned(float(x[0]), float(x[2]), float(x[4]))))
            return attitude_truth
        if n == "vehicle_attitude":  # the estimate's as the telemetry has it
            return lambda: (self._t, self._t, *_quaternion(*ned()[0:3]))
        if n in ("vehicle_angular_velocity", "vehicle_angular_velocity_groundtruth"):
            return lambda: (self._t, self._t, *ned()[3:6])
        return lambda: self._other(n, self._t, self._s)

    def _local(self, t_us: int, ned: list[float]) -> tuple[object, ...]:
        x, y, z, vx, vy, vz = ned[6:12]
        return (t_us, t_us, True, True, True, True, x, y, z, vx, vy, vz, vz, ned[2], *self._ref, -z, True)

    def _global(self, t_us: int, enu: Any) -> tuple[object, ...]:
        lat, lon, alt = enu_to_geodetic(float(enu[0]), float(enu[1]), float(enu[2]), self.home)
        return t_us, t_us, lat, lon, alt, self.home.alt_m, True

    def _other(self, n: str, t_us: int, s: VehicleSample) -> tuple[object, ...]:
        if n == "vehicle_attitude_setpoint":
            phi, theta, psi = (float(v) for v in s.attitude_sp)
            if math.isnan(phi):
                return (t_us, math.nan, math.nan, math.nan, *_NAN4)
            r, p, y = euler_enu_to_ned(phi, theta, psi)
            return (t_us, r, p, y, *quaternion_from_euler(r, p, y))
        if n in ("vehicle_local_position_setpoint", "trajectory_setpoint"):
            e, nn, u, ve, vn, vu, psi = (float(v) for v in s.setpoint)
            yaw = math.nan if math.isnan(psi) else euler_enu_to_ned(0.0, 0.0, psi)[2]
            return t_us, nn, e, -u, vn, ve, -vu, yaw
        if n == "actuator_motors":
            norm = (s.w2 * (1.0 / self.w2_max)).tolist()
            return (t_us, t_us, 0, *norm, *(math.nan,) * 8)
        if n == "actuator_outputs":
            pwm = [1000.0 + round(1000.0 * min(1.0, max(0.0, v))) for v in (s.w2 / self.w2_max).tolist()]
            return (t_us, 4, *pwm, *(0.0,) * 12)
        f = self.fault
        if n == "failure_detector_status":
            mask = 0
            if f.active:
                mask = 0b1111 if f.motor == 5 else (1 << (f.motor - 1) if 1 <= f.motor <= 4 else 0)
            return t_us, False, False, False, bool(mask), mask
        if n == "sim_fault":
            return (t_us, s.t_mission_us, f.motor, f.kind, f.active, f.gamma, f.onset_s,
                    *(s.w2_cap / self.w2_max).tolist())
        if n == "sim_wind":
            return t_us, s.t_mission_us, float(s.wind[1]), float(s.wind[0]), -float(s.wind[2])
        raise KeyError(n)

    # -- events ----------------------------------------------------------------------------------------------
    def status(self, t_us: int, st: Status) -> None:
        """The vehicle's status now: logged (vehicle_status, vehicle_land_detected) where it changed."""
        old = self.status_now
        self.status_now = st
        if (st.armed, st.nav_state, st.failsafe) != (old.armed, old.nav_state, old.failsafe) \
                or self._status_next["vehicle_status"] == 0:
            self._publish("vehicle_status", t_us, px4.REPUBLISH_MS["vehicle_status"])
        if (st.landed, st.maybe_landed) != (old.landed, old.maybe_landed) \
                or self._status_next["vehicle_land_detected"] == 0:
            self._publish("vehicle_land_detected", t_us, px4.REPUBLISH_MS["vehicle_land_detected"])

    def _publish(self, name: str, t_us: int, every_ms: int) -> None:
        st = self.status_now
        if name == "vehicle_status":
            self.writer.data(self.ids[name], (
                t_us, st.armed_time_us, st.takeoff_time_us,
                px4.ARMING_STATE_ARMED if st.armed else px4.ARMING_STATE_DISARMED, st.nav_state, int(st.failsafe),
                px4.VEHICLE_TYPE_ROTARY_WING, px4.MAV_TYPE_QUADROTOR, self.sysid, 1))
        else:
            self.writer.data(self.ids[name], (t_us, False, st.landed, st.maybe_landed, st.landed))
        self._status_next[name] = t_us + every_ms * 1000
        self._status_due = min(self._status_next.values())

    def text(self, t_us: int, level: int, text: str) -> None:
        """A logged string at MAVLink severity ``level`` (what the vehicle says in STATUSTEXT)."""
        self.writer.log(level, t_us, text)

    def param(self, name: str, value: float, integer: bool) -> None:
        self.writer.param(name, value, integer)

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()

    def abandon(self) -> None:
        self.writer.abandon()


def _quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    return quaternion_from_euler(float(roll), float(pitch), float(yaw))  # type: ignore[no-any-return]
