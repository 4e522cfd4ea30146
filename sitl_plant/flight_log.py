"""The vehicle's ULog logger, as PX4's with its default ``SDLOG_MODE`` 0: a log from arming to disarming, one file
per flight, in a log directory laid out as PX4 SITL's (``log/YYYY-MM-DD/HH_MM_SS.ulg``, UTC at arming), or one
file given by ``--ulog PATH`` (each arming starts it anew), or none (``--no-log``).

What goes in (mavframe.flight_ulog, mavframe.px4_topics): the info tags, every parameter with its value at arming
(and its default where that differs) and each change after, every STATUSTEXT the vehicle says with its severity,
and the topics, sampled as each state goes out to the companion (``state_sent``): the estimate the vehicle
publishes (the very float32 values of its telemetry), the true state as PX4 SITL's ground-truth topics, the motors,
the set-point the plant flies (a mode's leg, or the timed mission's schedule between its items), the status, the
fault and the wind. Logging reads the vehicle and never changes it, so lockstep flights stay bit-identical; the
sample is taken after the state datagram has gone, so the companion does not wait for it either.

A disk that fails a write abandons that log (quadrotor.storage): the file is closed where it is and the ground is
told once, as for the record and the tlog; the next arming tries again.
"""

from __future__ import annotations

import contextlib
import datetime
import logging
import math
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from mavframe.dialect import mavlink as mav
from mavframe.flight_mcap import FlightMcap
from mavframe.flight_ulog import FlightUlog, Status, VehicleSample
from mavframe.px4_topics import NAV_STATE_BY_SUB_MODE, NAV_STATE_TERMINATION
from quadrotor.geodetic import Home
from quadrotor.physics import Vehicle
from quadrotor.storage import describe
from sitl_plant.ftp_files import param_entries
from sitl_plant.params import PARAM_DEFS, Params

log = logging.getLogger("sitl_plant")

VERSION = (0, 1, 0)  # as AUTOPILOT_VERSION's flight_sw_version
_INTEGER = {d.name: d.integer for d in PARAM_DEFS}
_SETPOINTS = ("vehicle_local_position_setpoint", "trajectory_setpoint")
_STATUS_CHECK = ("vehicle_local_position_groundtruth",)  # every 20 ms
_FAULT = ("sim_fault", "failure_detector_status")


class LogHost(Protocol):
    sysid: int
    home: Home
    vehicle: Vehicle
    params: Params
    armed: bool
    running: bool
    faults: Any  # sitl_plant.param_service.FaultMonitor: .reported once the fault acts
    failsafe: Any  # sitl_plant.failsafe.Failsafe: .active
    life: Any  # sitl_plant.lifecycle.Lifecycle: .terminated

    def px4_mode(self) -> tuple[int, int]: ...
    def landed_state(self) -> int: ...


def software_version() -> str:
    """The git commit of the running source (PX4's ``ver_sw`` is its commit), else the package version."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                             text=True, timeout=5, check=False)
        if out.returncode == 0 and len(out.stdout.strip()) == 40:
            return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return ".".join(map(str, VERSION))


class NoLog:
    """``--no-log``: nothing to list, flush or close."""

    def files(self) -> list[tuple[str, Path]]:
        return []

    def flush(self) -> None:
        pass

    def active(self) -> Path | None:
        return None

    def poll(self) -> None:
        pass

    def close(self) -> None:
        pass

    def state_sent(self, ned_estimate: list[float], target: Any, missions: Any) -> None:
        pass


NO_LOG = NoLog()


class FlightLog:
    """``on_failure(log, error)`` is told once per file of a failed write."""

    @classmethod
    def of(cls, host: LogHost, log_dir: str | None, single: str | None,
           on_failure: Callable[[FlightLog, str], None] | None = None, mcap: str | None = None) -> FlightLog | None:
        if not log_dir and not single:
            return None
        return cls(host, Path(log_dir) if log_dir else None, Path(single) if single else None, on_failure,
                   Path(mcap) if mcap else None)

    def __init__(self, host: LogHost, log_dir: Path | None, single: Path | None,
                 on_failure: Callable[[FlightLog, str], None] | None = None, mcap: Path | None = None) -> None:
        self.host = host
        self.log_dir, self.single = log_dir, single
        self.on_failure = on_failure
        self.ulog: FlightUlog | None = None
        self.mcap_path = mcap  # --mcap PATH: the same samples as an MCAP, written anew at each arming
        self.mcap: Any = None  # mavframe.flight_mcap.FlightMcap while armed
        self.path: Path | None = None  # the file being written, or the last one written
        self.failure: str | None = None
        self.sample = VehicleSample()  # the estimate comes encoded (state_sent)
        self._status = Status()
        self._ver_sw = software_version()
        self._now_us: Callable[[], int] = lambda: 0
        self._closing = False

    def attach(self, now_us: Callable[[], int], announcer: Any, param_service: Any) -> None:
        """Stamp with ``now_us`` (the boot clock); log what ``announcer`` says and ``param_service`` changes."""
        self._now_us = now_us
        announcer.said = self.said
        param_service.changed = self.params_changed

    # -- arming to disarming ---------------------------------------------------------------------------------
    def _new_path(self) -> Path:
        if self.single is not None:
            return self.single
        assert self.log_dir is not None
        now = datetime.datetime.now(datetime.UTC)
        day = self.log_dir / now.strftime("%Y-%m-%d")
        day.mkdir(parents=True, exist_ok=True)
        p = day / now.strftime("%H_%M_%S.ulg")
        n = 1
        while p.exists():  # two flights in one second: PX4 would overwrite; keep both
            p = day / now.strftime(f"%H_%M_%S_{n}.ulg")
            n += 1
        return p

    def arming_changed(self, armed: bool) -> None:
        if armed:
            self._closing = False
            self._open()
        else:
            # closed at the loop's next turn (poll), so that what the vehicle says of the disarm is in the log
            self._status_now()
            self._closing = True

    def poll(self) -> None:
        if self._closing:
            self._closing = False
            self.close()

    def _open(self) -> None:
        self.close()
        self.failure = None
        h = self.host
        t = self._now_us()
        self.path = None
        try:
            self.path = self._new_path()
            uid = 0x51414446_54430000 | h.sysid  # AUTOPILOT_VERSION's uid
            major, minor, patch = VERSION
            self.ulog = FlightUlog(self.path, t, h.home, h.vehicle.airframe.w2_max, {
                "sys_name": "quadftc", "ver_hw": "SITL", "sys_os_name": "Linux", "sys_toolchain": "CPython",
                "ver_sw": self._ver_sw, "ver_sw_release": (major << 24) | (minor << 16) | (patch << 8) | 255,
                "sys_uuid": f"{uid:016x}", "time_ref_utc": 0}, param_entries(h.params), sysid=h.sysid)
            if self.mcap_path is not None:
                self.mcap = FlightMcap(self.mcap_path, h.home)
        except OSError as exc:
            self.path = self.path or self.single or self.log_dir
            self._fail(exc)
            return
        self._status = Status(armed=True, armed_time_us=t)
        self._status_now()
        log.info("ulog: logging to %s", self.path)

    def close(self) -> None:
        if self.mcap is not None:
            m, self.mcap = self.mcap, None
            try:
                m.close()
            except OSError as exc:
                self._fail(exc)
        if self.ulog is not None:
            u, self.ulog = self.ulog, None
            try:
                u.close()
            except OSError as exc:
                self._fail(exc)

    def flush(self) -> None:
        if self.ulog is not None:
            try:
                self.ulog.flush()
            except OSError as exc:
                self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        if self.mcap is not None:
            m, self.mcap = self.mcap, None
            with contextlib.suppress(OSError):
                m.abandon()
        if self.ulog is not None:
            u, self.ulog = self.ulog, None
            with contextlib.suppress(OSError):
                u.abandon()  # what the buffer held is lost, as a record's is
        self.failure = describe(exc)
        if self.on_failure is not None:
            self.on_failure(self, self.failure)

    def files(self) -> list[tuple[str, Path]]:
        """The vehicle's logs, oldest first, as (the path under the log directory, the file)."""
        if self.single is not None:
            return [(self.single.name, self.single)] if self.single.is_file() else []
        assert self.log_dir is not None
        if not self.log_dir.is_dir():
            return []
        return [(p.relative_to(self.log_dir).as_posix(), p) for p in sorted(self.log_dir.glob("*/*.ulg"))]

    def active(self) -> Path | None:
        return self.path if self.ulog is not None else None

    # -- what is logged --------------------------------------------------------------------------------------
    def flight_started(self) -> None:
        if self.ulog is not None:
            t = self._now_us()
            self._status.takeoff_time_us = t
            self.ulog.restart_schedule(t)  # samples at whole intervals of mission time, as the lab's ULogs

    def state_sent(self, ned_estimate: list[float], target: Any, missions: Any) -> None:
        """A state went to the companion: sample what is due (``ned_estimate`` the 12 float32 values it carried;
        ``target`` the mode's POSITION_TARGET_LOCAL_NED or None; ``missions`` the mission server, whose schedule
        is the set-point while the timed mission runs)."""
        u = self.ulog
        if u is None:
            return
        t = self._now_us()
        if not u.due(t):
            return
        schedule = missions.schedule if missions.started and not missions.paused else None
        offset_us = missions.offset_us
        v = self.host.vehicle
        s = self.sample
        s.t_mission_us = v.t_us
        s.x_true = v.x
        s.ned_est = ned_estimate
        s.w2 = v.w2_applied
        s.w2_cap = v.w2_cap
        s.wind = v.air_velocity
        sp = s.setpoint
        if not u.due_any(t, _SETPOINTS):
            pass  # not needed this period (np.interp is a tenth of the log's cost)
        elif target is not None:
            sp[:] = (target.y, target.x, -target.z, target.vy, target.vx, -target.vz, math.pi / 2 - target.yaw)
        elif schedule is not None:
            tm = (v.t_us - offset_us) * 1e-6
            pts = schedule.points
            for i in range(3):
                sp[i] = np.interp(tm, schedule.times, pts[:, i])
            sp[3:6] = np.nan
            sp[6] = np.interp(tm, schedule.times, schedule.yaw)
        else:
            sp[:] = np.nan
        if u.due_any(t, _STATUS_CHECK):
            self._status_now()  # a change is logged within 20 ms of mission time (and at once on arming)
        if u.due_any(t, _FAULT):
            self._fault()
        try:
            u.write(t, s)
            if self.mcap is not None:
                self.mcap.write(t, s)  # the ULog's very sample, at its time: another writer over the same stream
        except OSError as exc:
            self._fail(exc)

    def _fault(self) -> None:
        assert self.ulog is not None
        p = self.host.params
        f = self.ulog.fault
        f.motor, f.kind = int(p["SIM_FAULT_MOT"]), int(p["SIM_FAULT_KIND"])
        f.gamma, f.onset_s = p["SIM_FAULT_GAMMA"], p["SIM_FAULT_T"]
        f.active = bool(self.host.faults.reported)  # the fault acts (FaultMonitor told the ground)

    def _status_now(self) -> None:
        u = self.ulog
        if u is None:
            return
        h = self.host
        st = self._status
        st.armed = h.armed
        _main, sub = h.px4_mode()
        st.nav_state = NAV_STATE_TERMINATION if h.life.terminated else NAV_STATE_BY_SUB_MODE.get(sub, 4)
        st.failsafe = h.failsafe.active
        landed = h.landed_state()
        st.landed = landed == mav.MAV_LANDED_STATE_ON_GROUND
        st.maybe_landed = landed in (mav.MAV_LANDED_STATE_ON_GROUND, mav.MAV_LANDED_STATE_LANDING)
        try:
            u.status(self._now_us(), Status(**vars(st)))
        except OSError as exc:
            self._fail(exc)

    def said(self, severity: int, text: str) -> None:
        if self.ulog is not None:
            try:
                self.ulog.text(self._now_us(), severity, text)
            except OSError as exc:
                self._fail(exc)

    def params_changed(self, names: tuple[str, ...]) -> None:
        if self.ulog is not None:
            try:
                for n in names:
                    self.ulog.param(n, self.host.params[n], _INTEGER[n])
            except OSError as exc:
                self._fail(exc)
