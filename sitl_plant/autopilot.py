"""The plant daemon: a :class:`~quadrotor.physics.Vehicle` that, from the outside, is a PX4-like autopilot.

One thread, one ``select`` loop over the links (companion, GCS, optional listening GCS port). Before a mission
the plant answers at wall-clock pace; from ``MAV_CMD_MISSION_START`` on an armed vehicle it steps the physics,
either in lockstep with the companion (default: one period per answer to the last state, bit-identical to the
in-process simulation) or paced by the wall clock (``--realtime``, zero-order hold of the last command): the two
pacings are sitl_plant/pacing.py's. The flight modes are sitl_plant/flight_modes.py's, arming and a flight's start and
end sitl_plant/lifecycle.py's, the select loop sitl_plant/select_loop.py's, the protocols live in their own modules;
this one builds the vehicle and wires them, and holds the physics step, the companion's answers and what is sent
when (states, streams, heartbeats).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from mavframe.dialect import mavlink as mav
from quadrotor.airframe import load_airframe
from quadrotor.fault import FAULT_CODE_BY_KIND
from quadrotor.physics import Timing, Vehicle
from quadrotor.protocol import PX4_MAIN_AUTO, VehicleEvent
from quadrotor.wind import TURBULENCE_LEVELS
from sitl_plant.announcer import Announcer
from sitl_plant.clocks import BootClock
from sitl_plant.commands import Commands
from sitl_plant.config import PlantConfig, warm_up_kernels
from sitl_plant.deadlines import DeadlineMonitor
from sitl_plant.failsafe import Failsafe
from sitl_plant.flight_log import NO_LOG, FlightLog
from sitl_plant.flight_modes import FlightModes, NavState
from sitl_plant.ftp import FtpServer
from sitl_plant.ftp_files import Output, PlantFiles, param_entries
from sitl_plant.geofence_monitor import GeofenceMonitor
from sitl_plant.lifecycle import Lifecycle
from sitl_plant.links import Link
from sitl_plant.lockstep import LockstepCounters, StatePacker, clamp_controls
from sitl_plant.log_server import LogServer
from sitl_plant.mission_server import MissionServer
from sitl_plant.pacing import Lockstep, RealTime, WallSlots
from sitl_plant.param_service import FaultMonitor, ParamService
from sitl_plant.params import LOSS_LAND, PARAM_DEFS, Params
from sitl_plant.plant_report import report_at_exit
from sitl_plant.record import Record
from sitl_plant.routing import Router
from sitl_plant.select_loop import SelectLoop
from sitl_plant.telemetry import COMPANION_DEFAULT_HZ, GCS_DEFAULT_HZ, STATE_TRIPLE, Builders, Streams
from sitl_plant.tlog import Tlog

log = logging.getLogger("sitl_plant")

COMPID = mav.MAV_COMP_ID_AUTOPILOT1
MAX_WAIT_S = 0.1  # longest select() sleep: bounds the reaction to signals
MAX_CATCHUP_PERIODS = 50  # real time: a loop stall longer than this is skipped, not replayed
STATUSTEXT_LEN = 50
INTEGER_PARAMS = {d.name: d.integer for d in PARAM_DEFS}


class Autopilot:
    def __init__(self, cfg: PlantConfig) -> None:
        self.cfg = cfg
        self.sysid, self.compid = cfg.sysid, COMPID
        self.home = cfg.home  # the local frame's origin (PX4's global origin): fixed for the plant's life
        self.extra_faults = cfg.extra_faults  # further faults (--fault), beside the SIM_FAULT_* one
        self.home_enu = np.zeros(3)  # home (RTL's target, HOME_POSITION): the origin until MAV_CMD_DO_SET_HOME
        self.airframe = cfg.mismatch.plant(load_airframe(cfg.airframe))
        self.timing = Timing(cfg.state_rate_hz, cfg.physics_rate_hz)
        self.period_us = self.timing.period_us
        self.params = Params()
        f = cfg.fault
        if f.kind != "none":
            self.params.set("SIM_FAULT_MOT", f.motor)
            self.params.set("SIM_FAULT_KIND", FAULT_CODE_BY_KIND[f.kind])
            # float64 as given, as the in-process simulation has them
            self.params.values["SIM_FAULT_GAMMA"] = f.gamma
            self.params.values["SIM_FAULT_RAMP"] = f.ramp_s
            self.params.values["SIM_FAULT_LEVEL"] = f.level
        self.params.values["SIM_FAULT_T"] = f.onset_s
        w = cfg.world.wind
        self.params.values["SIM_WIND_SPD"] = w.speed
        self.params.values["SIM_WIND_DIR"] = w.direction_deg
        self.params.set("SIM_WIND_TURB", TURBULENCE_LEVELS.index(w.turbulence))
        self.params.set("COM_OF_LOSS_T", cfg.loss_timeout_s)
        self.params.set("COM_OBL_ACT", cfg.loss_action)
        self.vehicle = Vehicle(self.airframe, fault=(*self.params.faults(), *cfg.extra_faults), timing=self.timing,
                               world=cfg.world)
        self.vehicle.reset()
        warm_up_kernels(self.airframe, self.timing, self.home)
        self.hover_w2 = self.airframe.hover_w2
        self.storage_failures: list[dict[str, Any]] = []
        self.tlog = Tlog(cfg.tlog, self._storage_failed) if cfg.tlog else None
        self.links: list[Link] = []
        self.companion = self._open("companion", cfg.companion, 1)
        # answers are timed from their arrival on the socket, not from when this loop got round to reading them
        self.companion.stamp_arrivals()
        self.gcs = self._open("gcs", cfg.gcs, 2)
        self.gcs_listen = self._open("gcs-listen", cfg.gcs_listen, 3) if cfg.gcs_listen else None
        self.announcer = Announcer(self.links, self.companion)
        self.announcer.time_us = self.time_us
        self.broadcast, self.statustext, self.refuse = (self.announcer.broadcast, self.announcer.statustext,
                                                        self.announcer.refuse)
        self.answering = self.announcer.answering
        self.faults = FaultMonitor(self.params, self.vehicle, cfg.extra_faults, self.statustext)
        self.param_service = ParamService(self.params, (self.sysid, self.compid), self.links, self.refuse,
                                          self.faults, self.vehicle)
        self.streams = {lk: Streams(COMPANION_DEFAULT_HZ if lk is self.companion else GCS_DEFAULT_HZ,
                                    self.period_us) for lk in self.links}
        self.builders = Builders(self)
        self.packer = StatePacker(self.companion, self.sysid, self.compid, self.home)
        self.missions = MissionServer(self.sysid, self.compid, self.home, lambda: self.running, self.statustext,
                                      self.refuse, self.broadcast)
        self.commands = Commands(self)
        self.failsafe = Failsafe()
        self.record = Record(cfg.record, self._storage_failed) if cfg.record else None
        self.flight_log = FlightLog.of(self, cfg.log_dir, cfg.ulog, self._storage_failed, cfg.mcap)
        fl = self.flight_log or NO_LOG
        self.ftp = FtpServer(PlantFiles(lambda: param_entries(self.params), [
            Output(Path(p), f.flush) for p, f in ((cfg.tlog, self.tlog), (cfg.record, self.record)) if p and f],
            fl.files, fl.flush))
        self.log_server = LogServer((self.sysid, self.compid), fl)
        self.counters = LockstepCounters()
        self.modes = FlightModes(self)  # the flight mode and the set-point it flies
        self.life = Lifecycle(self)  # arming, a flight's start and end, how the last one ended
        self.geofence = GeofenceMonitor.attach(self)  # the fence and rally plans, the breach check, RTL's target
        self.clamp_reported = False
        self.boot = BootClock(time.monotonic())
        if self.flight_log is not None:  # it hears the texts and the parameter changes, on the boot clock
            self.flight_log.attach(lambda: self.boot.us, self.announcer, self.param_service)
        self._w2_cmd = np.zeros(4)
        self.held = [0.0] * 4
        self.clock = RealTime() if cfg.realtime else Lockstep(cfg.resend_timeout_s, cfg.poll_s, cfg.speed_factor)
        self.slots = WallSlots(self.period_us * 1e-6, cfg.spin_s)  # real time, and any flight under a failsafe
        self.last_valid = 0.0  # the last valid answer (lockstep: or the last state sent), for COM_OF_LOSS_T
        self._last_hb = {lk: -math.inf for lk in self.links}
        self.overruns = 0
        self.deadlines = DeadlineMonitor(self.period_us * 1e-6)
        self.loop = SelectLoop(self, Router(self.sysid, self.compid) if cfg.forward else None)

    def _open(self, name: str, url: str, link_id: int) -> Link:
        key = self.cfg.signing_key
        if name == "companion" and self.cfg.companion_signing_key is not None:
            key = self.cfg.companion_signing_key
        lk = Link(name, url, self.sysid, COMPID, link_id, key, self.tlog)
        self.links.append(lk)
        return lk

    # -- status ------------------------------------------------------------------------------------------------
    def time_us(self, link: Link) -> int:
        """The time stamps a link gets (sitl_plant/clocks.py): mission time to the companion, boot time to the
        ground."""
        return self.vehicle.t_us if link is self.companion else self.boot.us

    @property
    def armed(self) -> bool:
        return self.life.armed

    @property
    def running(self) -> bool:
        """A flight was started (mission or takeoff) and the vehicle steps."""
        return self.life.running

    @property
    def companion_lost(self) -> bool:
        return self.life.companion_lost

    @property
    def epoch(self) -> int:
        return self.life.epoch

    @property
    def stepping(self) -> bool:
        return self.running and not self.vehicle.crashed

    @property
    def self_paced(self) -> bool:
        return self.clock.self_paced or self.failsafe.active

    def px4_mode(self) -> tuple[int, int]:
        if self.failsafe.active and self.failsafe.action == LOSS_LAND and self.stepping:
            return PX4_MAIN_AUTO, NavState.LAND
        return PX4_MAIN_AUTO, self.modes.mode

    def system_status(self) -> int:
        life = self.life
        if self.vehicle.crashed and not life.landed_by_failsafe:
            return mav.MAV_STATE_EMERGENCY
        if life.terminated:
            return mav.MAV_STATE_FLIGHT_TERMINATION
        if self.faults.reported or life.companion_lost:
            return mav.MAV_STATE_CRITICAL
        return mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY

    def landed_state(self) -> int:
        v = self.vehicle
        if self.failsafe.active and self.failsafe.action == LOSS_LAND and self.stepping:
            return mav.MAV_LANDED_STATE_LANDING
        if self.stepping and self.modes.landing():
            return mav.MAV_LANDED_STATE_LANDING
        if self.stepping and self.modes.mode == NavState.TAKEOFF:
            return mav.MAV_LANDED_STATE_TAKEOFF
        if not v.taken_off or (v.crashed and v.crash_reason == "ground impact"):
            return mav.MAV_LANDED_STATE_ON_GROUND
        return mav.MAV_LANDED_STATE_IN_AIR

    def link_stats_total(self) -> tuple[int, int]:
        good = sum(lk.stats.rx_packets for lk in self.links)
        bad = sum(lk.stats.rx_bad + lk.stats.rx_rejected_unsigned for lk in self.links)
        return good, bad

    # -- outgoing ----------------------------------------------------------------------------------------------
    def _storage_failed(self, out: Record | Tlog | FlightLog, error: str) -> None:
        """A record's disk failed it (quadrotor.storage): the vehicle flies on; the ground is told once per file."""
        what = "record" if isinstance(out, Record) else "tlog" if isinstance(out, Tlog) else "ulog"
        t = self.vehicle.t_us * 1e-6
        self.storage_failures.append({"output": what, "path": str(out.path), "error": error, "t": t})
        self.statustext(mav.MAV_SEVERITY_CRITICAL, f"storage: {what} {out.path.name}: {error}; incomplete from "
                                                  f"t={t:.3f}, flight goes on", event=VehicleEvent.STORAGE_FAILED)

    def send_state(self, now: float, resend: bool = False) -> None:
        s, h = self.builders.fields()
        data = self.packer.datagram_from_fields(self.vehicle.t_us, s, h)
        if self.modes.target is not None:  # the set-point first: it applies to the state that follows it
            data = self.companion.pack(self.modes.target) + data
        self.companion.send_raw(data, frames=3 if self.modes.target is None else 4)
        self.deadlines.sent(self.vehicle.t_us, time.monotonic())
        owed = self.clock.sent(now)
        # after the datagram has gone: the companion does not wait for the log
        (self.flight_log or NO_LOG).state_sent(s, self.modes.target, self.missions)
        if resend:
            self.counters.resends += 1
        else:
            self.counters.states_sent += 1
            if owed:
                # lockstep: the companion is late only from the moment it has a state to answer (a slow period
                # on our side, e.g. the first one loading the compiled kernels, is not the companion's)
                self.last_valid = now

    def _run_streams(self, now: float) -> None:
        t = self.boot.us
        for lk, st in self.streams.items():
            if t < st.next_due:
                continue
            skip = STATE_TRIPLE if (lk is self.companion and self.stepping) else ()
            for msgid in st.due(t, skip):
                msg = self.builders.build(msgid, self.time_us(lk))
                if msg is not None:
                    lk.send(msg)
                if msgid == mav.MAVLINK_MSG_ID_HEARTBEAT:
                    self._last_hb[lk] = now

    # -- commands ----------------------------------------------------------------------------------------------
    def arm(self) -> int:
        return self.life.arm()

    def disarm(self, force: bool = False) -> int:
        return self.life.disarm(force)

    def start_mission(self, first_item: int, retransmission: bool = False) -> int:
        return self.life.start_mission(first_item, retransmission)

    def start_flight(self, mode: int) -> int:
        return self.life.start_flight(mode)

    def disarm_landed(self) -> None:
        self.life.disarm_now()

    def announce_state(self) -> None:
        self.broadcast(self.builders.heartbeat())

    def state_moved(self) -> None:
        self.builders.invalidate()

    def restart_pacing(self, now: float) -> None:
        self.clamp_reported = False
        self.held = [0.0] * 4
        self.last_valid = now
        self.clock.start(now)
        self.slots.restart(now + self.period_us * 1e-6)
        self.deadlines = DeadlineMonitor(self.period_us * 1e-6)

    def to_ground(self, msg: Any, msgid: int) -> None:
        for lk in self.links:
            if lk is not self.companion:
                lk.send(msg)
                self.streams[lk].sent(msgid, self.boot.us)

    def set_home(self, enu: np.ndarray) -> int:
        """MAV_CMD_DO_SET_HOME: home moves (RTL flies there; GLOBAL_POSITION_INT.relative_alt is above it); the
        local frame and the missions keep the origin. HOME_POSITION goes to the ground at once, as PX4 sends it."""
        self.home_enu = np.array(enu, dtype=float)
        lat, lon, alt = self.builders.home_geodetic()
        self.statustext(mav.MAV_SEVERITY_INFO, f"home: set to {lat:.7f}, {lon:.7f}, {alt:.2f} m")
        self.to_ground(self.builders.home_position(self.boot.us), mav.MAVLINK_MSG_ID_HOME_POSITION)
        return mav.MAV_RESULT_ACCEPTED

    def set_message_interval(self, link: Link, msgid: int, us: float) -> bool:
        return self.streams[link].set_interval(msgid, us, self.boot.us)

    def get_message_interval(self, link: Link, msgid: int) -> int | None:
        return self.streams[link].get_interval(msgid)

    # -- the physics -------------------------------------------------------------------------------------------
    def _step(self, w2_cmd: list[float], now: float) -> None:
        v = self.vehicle
        t0 = v.t_us
        self.faults.check_onset(t0, self.period_us, self.timing.substeps)
        rec = self.record
        xs = v.x.tolist() if rec is not None else None
        cmd = self._w2_cmd
        if self.modes.landed_at_us is not None:
            w2_cmd = [0.0] * 4  # landed: the motors stop, whatever the controller says (PX4's land detector)
        cmd[0], cmd[1], cmd[2], cmd[3] = w2_cmd
        v.step(cmd)
        if rec is not None:
            rec.row(t0, xs, w2_cmd, v.w2_applied, v.w2_cap)  # type: ignore[arg-type]
        self.boot.step(self.period_us)
        if self.missions.started:
            for msg in self.missions.progress(v.t_us):
                self.broadcast(msg)
        if v.crashed and not self.modes.touchdown():
            self.life.crashed()
        elif self.running:
            self.geofence.check()
            self.modes.navigate()
        self._run_streams(now)

    def on_controls(self, time_usec: int, controls: tuple[float, ...] | list[float], mode: int,
                     now: float) -> None:
        c = self.counters
        if not self.stepping or self.failsafe.active or not self.armed:
            c.ignored_answers += 1
            return
        if not mode & mav.MAV_MODE_FLAG_SAFETY_ARMED:
            c.unarmed_answers += 1
            return
        if len(controls) < 4:
            return
        vals, bad = clamp_controls(controls)
        if not self.clock.accepts(time_usec, self.vehicle.t_us):
            c.stale_answers += 1
            return
        c.answers += 1
        self.deadlines.answered_at(time_usec, now)
        if bad:
            c.clamped_values += bad
            if not self.clamp_reported:
                self.clamp_reported = True
                self.statustext(mav.MAV_SEVERITY_WARNING,
                                f"actuators: clamped {bad} control value(s) outside [0, 1] at t="
                                f"{self.vehicle.t_us * 1e-6:.3f}")
        self.last_valid = now
        w2 = self.airframe.w2_max
        self.held = [vals[0] * w2, vals[1] * w2, vals[2] * w2, vals[3] * w2]
        if not self.clock.steps_on_answer:
            return  # real time: held until the next slot
        self.clock.answered()
        self._step(self.held, now)
        if self.stepping:
            t = time.monotonic()
            if not self.clock.waits_for_slot(self.vehicle.t_us, t):  # paced: it goes out at its slot (tick)
                self.send_state(t)

    # -- the loop (sitl_plant/select_loop.py) ------------------------------------------------------------
    def tick(self, now: float) -> None:
        if self.stepping:
            self.boot.hold_wall(now)
        else:
            self.boot.follow_wall(now)
        if self.stepping:
            loss_t = self.params["COM_OF_LOSS_T"]
            if not self.failsafe.active and now - self.last_valid >= loss_t:
                self.life.lose_companion(now)
            if self.self_paced and self.stepping:
                slots = self.slots
                n = 0
                while self.stepping and now >= slots.next and n < MAX_CATCHUP_PERIODS:
                    if self.failsafe.active:
                        cmd = self.failsafe.command(self.hover_w2)
                    else:
                        cmd = self.held
                        self.deadlines.stepped(slots.next, now)
                    self._step(cmd, now)
                    if self.stepping:
                        self.send_state(now)
                    slots.next += slots.period_s
                    n += 1
                if n == MAX_CATCHUP_PERIODS:
                    self.overruns += 1
                    slots.restart(now)
            elif (what := self.clock.due(now)) is not None:
                self.send_state(now, resend=what == "resend")
        self.life.check_preflight(now)
        (self.flight_log or NO_LOG).poll()
        self.log_server.poll(now)
        self.missions.poll(now)
        self._run_streams(now)
        for lk in self.links:
            if now - self._last_hb[lk] >= 1.0:
                lk.send(self.builders.heartbeat())
                self._last_hb[lk] = now
                self.streams[lk].sent(mav.MAVLINK_MSG_ID_HEARTBEAT, self.boot.us)

    def wait_s(self, now: float) -> float:
        t = now + MAX_WAIT_S
        if self.stepping:
            if self.self_paced:
                t = min(t, self.slots.next - self.slots.spin_s)
            else:
                t = min(t, self.clock.wake_at(self.last_valid + self.params["COM_OF_LOSS_T"]))
        else:
            due = min(st.next_due for st in self.streams.values())
            t = min(t, now + max(0.0, (due - self.boot.us) * 1e-6))
        for d in (self.missions.next_deadline(), self.log_server.wake_at()):
            if d is not None:
                t = min(t, d)
        t = min(t, min(self._last_hb.values()) + 1.0)
        return max(0.0, t - now)

    def run(self) -> None:
        self.loop.run(f"plant up: sysid {self.sysid}, companion {self.cfg.companion} (local "
                      f"{self.companion.local_address}), gcs {self.cfg.gcs} (local {self.gcs.local_address})"
                      f"{f', gcs-listen {self.cfg.gcs_listen}' if self.gcs_listen else ''}, {self.clock.name}")

    def close(self) -> None:
        self.ftp.close()
        self.log_server.close()
        (self.flight_log or NO_LOG).close()  # cut cleanly where the flight is (SIGINT/SIGTERM)
        if self.record is not None:
            if self.running:
                self.record.end(self.vehicle.t_us, self.vehicle.x.tolist())
            self.record.close()
        if self.tlog is not None:
            self.tlog.close()
        for lk in self.links:
            lk.close()
        report_at_exit(self)
