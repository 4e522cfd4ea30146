"""One flight through the real stack: the plant and the companion as processes, ``quadftc`` as the ground station.

The sequence is a GCS's: wait for the vehicle's heartbeat, upload the mission, arm, ``MAV_CMD_MISSION_START``,
watch the telemetry, and at the end (duration of mission time reached, a crash, a wall-clock timeout) disarm. The
flight directory then gets the plant's tlog, both processes' full-rate records, the merged ``flight.csv``, the
plots and ``summary.json``, judged from the records by the same accumulator as ``quadftc simulate``.

With ``connect`` the plant and companion are somebody else's (started by hand, or a real autopilot): only the
GCS part runs, and the verdict needs their record files to be exact (see docs/ground.md).
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadftc.cli.progress import Progress
from quadftc.ground.gcs import GroundStation, GroundStationError, mavlink, result_text, state_text
from quadftc.ground.mission_client import MissionClient, MissionProtocolError, ProtocolTimeouts
from quadftc.ground.processes import Children
from quadftc.ground.stack_args import companion_args, free_udp_port, plant_args
from quadftc.ground.stack_records import load_stack_flight, start_difference
from quadftc.lab.flight_data import FlightData
from quadftc.lab.flight_dir import write_flight_dir
from quadftc.lab.plotting import plots_module
from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import build_summary
from quadlaws.reference import mode_code, reference_at
from quadrotor.mission import MissionItem

EXIT_COMPLETED, EXIT_CRASHED, EXIT_NOT_FLOWN = 0, 1, 2
END_ACTIONS = ("disarm", "land", "none")
READY_TIMEOUT_S = 60.0  # companion: start-up (a cold numba cache compiles its kernels) and mission download
START_HEARTBEAT_TIMEOUT_S = 60.0  # the plant fly starts: the same
STALL_TIMEOUT_S = 10.0  # no mission time progress for this long (wall) = the stack has stalled
EXTRA_PERIODS = 3  # periods the plant must fly beyond the end so that the end row is in its record
# The watch looks at the flight at least every this much mission time (and at once on a crash or failsafe text).
# Reading for a fixed wall time instead let a 30x lockstep flight run 1.5 s of mission time between looks, past
# the end and past an error excursion.
WATCH_STEP_S = 0.1


class NotFlown(Exception):  # noqa: N818 - an outcome, not a bug
    """The flight could not be flown; the message says why, on one line."""


@dataclass
class FlyOptions:
    out: Path
    realtime: bool = False
    connect: str | None = None  # fly a vehicle that is already running
    plant_record: Path | None = None  # with connect: the record files the running processes write
    companion_record: Path | None = None
    heartbeat_timeout_s: float | None = None  # default: 10 s with connect, START_HEARTBEAT_TIMEOUT_S otherwise
    wall_timeout_s: float | None = None  # default: 2 x duration + 60 s
    end_action: str | None = None  # None: disarm what we started, land what we connected to
    plots: bool = True
    progress: bool = True
    mqtt: str | None = None  # passed to the companion
    signing_key: str | None = None  # MAVLink 2 signing of the companion link, as given (hex, passphrase, @FILE)
    companion_mqtt_flags: tuple[str, ...] = ()  # who the companion obeys on MQTT (--command-key, anonymous)
    log_level: str = "INFO"
    label: str = "fly"
    ulog: bool = True  # the vehicle's ULog as flight.ulg (sitl_plant --ulog), else none (--no-log)


@dataclass
class FlyOutcome:
    code: int
    reason: str
    out: Path
    summary: dict[str, Any] | None = None
    data: FlightData | None = None
    pids: list[int] = field(default_factory=list)


class FlightRunner:
    def __init__(self, scenario: Scenario, opts: FlyOptions) -> None:
        self.sc = scenario
        self.opts = opts
        self.out = opts.out
        self.progress = Progress(opts.label, enabled=opts.progress)
        sched = scenario.schedule()
        self._times, self._points, self._yaws = sched.times, sched.points, sched.yaw
        self._ref_mode = mode_code(scenario.controller.reference)
        self._ref = np.zeros(10)
        self.position_error(0.0, (0.0, 0.0, 0.0))  # load (or compile) the kernel now, not mid-flight
        self.children: Children | None = None
        self.gcs: GroundStation | None = None
        self.wall_start: float | None = None
        self.wall_end: float | None = None
        self.end_reason = ""
        self.plant_crash: str | None = None
        self.experiment_end: str | None = None
        self.disarm_result: str | None = None
        self.exit_codes: dict[str, int] = {}
        self.phases: dict[str, float] = {}  # wall seconds of each step, for the summary
        self._t_phase = time.monotonic()

    def _phase(self, name: str) -> None:
        now = time.monotonic()
        self.phases[name] = round(now - self._t_phase, 3)
        self._t_phase = now

    # ------------------------------------------------------------------------------------------------ helpers
    def position_error(self, t_s: float, p: tuple[float, float, float]) -> float:
        reference_at(t_s, self._times, self._points, self._yaws, self._ref_mode, self._ref)
        r = self._ref
        return math.sqrt((p[0] - r[0]) ** 2 + (p[1] - r[1]) ** 2 + (p[2] - r[2]) ** 2)

    def _child_dead(self) -> str | None:
        if self.children is None:
            return None
        c = self.children.dead()
        if c is None:
            return None
        return f"{c.name} exited with code {c.popen.returncode}: {c.last_log_line()} (log: {c.log_path})"

    def _fault_state(self, t_s: float) -> str:
        f = self.sc.fault
        if f.active_kind == "none":
            return "none"
        state = "ACTIVE" if t_s >= f.onset_s else f"at {f.onset_s:g} s"
        return f"motor {f.motor} {f.kind} gamma {f.gamma:g} {state}"

    # ------------------------------------------------------------------------------------------------ the flight
    def run(self, items: list[MissionItem]) -> FlyOutcome:
        self.out.mkdir(parents=True, exist_ok=True)
        for stale in ("plant.csv", "companion.csv", "plant.tlog", "companion-stats.json", "plant-stats.json",
                      "summary.json", "flight.ulg"):
            with contextlib.suppress(FileNotFoundError):
                (self.out / stale).unlink()
        pids: list[int] = []
        try:
            with contextlib.ExitStack() as stack:
                if self.opts.connect:
                    self.gcs = stack.enter_context(GroundStation(self.opts.connect))
                else:
                    self.gcs = stack.enter_context(GroundStation("udpin:127.0.0.1:0"))
                    self.children = stack.enter_context(Children(self.out / "logs"))
                    self._start_processes()
                    pids = self.children.pids
                self._fly(items)
                if self.children is not None:
                    self.exit_codes = self.children.stop_all()
                    self._phase("disarm_and_stop")
        except NotFlown as exc:
            self.progress.done()
            return FlyOutcome(EXIT_NOT_FLOWN, str(exc), self.out, pids=pids)
        except GroundStationError as exc:
            self.progress.done()
            return FlyOutcome(EXIT_NOT_FLOWN, str(exc), self.out, pids=pids)
        finally:
            self.progress.done()
        outcome = self._judge()
        outcome.pids = pids
        return outcome

    def _start_processes(self) -> None:
        assert self.children is not None and self.gcs is not None
        cport = free_udp_port()
        o = self.opts
        self.children.start("plant", "sitl_plant", plant_args(self.sc, self.gcs.local_port, cport, self.out,
                                                               o.realtime, o.log_level, o.signing_key, o.ulog))
        self.children.start("companion", "companion", [*companion_args(self.sc, cport, self.out, o.mqtt,
                                                                       o.log_level, o.signing_key),
                                                        *o.companion_mqtt_flags])

    def _fly(self, items: list[MissionItem]) -> None:
        gcs = self.gcs
        assert gcs is not None
        v = gcs.view
        hb = self.opts.heartbeat_timeout_s or (10.0 if self.opts.connect else START_HEARTBEAT_TIMEOUT_S)
        gcs.wait_vehicle(hb, self._child_dead)
        self._phase("start_to_heartbeat")
        if v.armed:
            raise NotFlown(f"the vehicle (system {v.system}) is armed already; disarm it before a flight")
        if self.children is not None:
            self._wait_companion("event connected", 0, "connect to the plant")
        try:
            MissionClient.attach(gcs.conn, v.system, v.component, ProtocolTimeouts()).upload(items)
        except MissionProtocolError as exc:
            raise NotFlown(f"mission upload failed: {exc}") from None
        self.progress.message(f"uploaded {len(items)} items from {self.sc.mission_path} to system {v.system}")
        t_arm = time.monotonic()
        mark = self._companion_log_len()
        r = gcs.arm()
        if r != 0:
            raise NotFlown(f"arm refused: {result_text(r)}" + self._said(t_arm))
        if self.children is not None:
            self._wait_companion("event armed", mark, "see the vehicle armed")
            mark = self._companion_log_text().index("event armed", mark)
            self._wait_companion("event mission_downloaded", mark, "download the mission after arming")
        else:
            gcs.pump(1.0)  # give a companion we do not see time to fetch the mission after arming
        t_start = time.monotonic()
        r = gcs.start_mission()
        if r != 0:
            with contextlib.suppress(GroundStationError):
                gcs.disarm(force=False)
            raise NotFlown(f"mission start refused: {result_text(r)}" + self._said(t_start))
        self._phase("upload_arm_ready_start")
        self.wall_start = time.monotonic()
        self.progress.message(f"mission started ({'real time' if self.opts.realtime else 'lockstep'}); flying "
                              f"{self.sc.duration_s:g} s of mission time")
        try:
            self._watch()
        finally:
            self.wall_end = time.monotonic()
            self._phase("flight")
            self._end()

    def _said(self, since: float) -> str:
        assert self.gcs is not None
        text = self.gcs.newest_text(since)
        return f" (the vehicle said: {text})" if text else ""

    def _companion_log_text(self) -> str:
        return self.children.children[1].log_text() if self.children is not None else ""

    def _companion_log_len(self) -> int:
        return len(self._companion_log_text())

    def _wait_companion(self, text: str, after: int, what: str) -> None:
        assert self.children is not None and self.gcs is not None
        comp = self.children.children[1]
        deadline = time.monotonic() + READY_TIMEOUT_S
        while text not in comp.log_text()[after:]:
            why = self._child_dead()
            if why:
                raise NotFlown(why)
            if time.monotonic() > deadline:
                raise NotFlown(f"the companion did not {what} within {READY_TIMEOUT_S:g} s "
                               f"(last log line: {comp.last_log_line()})")
            self.gcs.pump(0.05)

    def _watch(self) -> None:
        gcs = self.gcs
        assert gcs is not None and self.wall_start is not None
        v = gcs.view
        sc = self.sc
        period_s = sc.timing.period_us * 1e-6
        end_t = sc.duration_s + EXTRA_PERIODS * period_s
        wall_timeout = self.opts.wall_timeout_s or (2.0 * sc.duration_s + 60.0)
        max_err = sc.criteria.max_position_error_m
        max_tilt = math.radians(sc.criteria.max_tilt_deg)
        last_t, last_progress_wall = -1.0, time.monotonic()
        stop_at: float | None = None  # mission time at which to end (after an experiment crash)
        while True:
            look_at = min(end_t, stop_at if stop_at is not None else math.inf, max(last_t, 0.0) + WATCH_STEP_S)
            gcs.pump(0.05, lambda _m, at=look_at: v.mission_time_s >= at or v.ended_by_vehicle)
            now = time.monotonic()
            t = v.mission_time_s
            err = self.position_error(t, v.position_enu)
            elapsed = now - self.wall_start
            self.progress.update(t, sc.duration_s, err, v.w2_normalised, self._fault_state(t),
                                 t / elapsed if elapsed > 0.5 else None)
            if t > last_t:
                last_t, last_progress_wall = t, now
            if v.crash_text is not None or v.system_status == mavlink.MAV_STATE_EMERGENCY:
                self.plant_crash = v.crash_text or f"system status {state_text(v.system_status)}"
                self.end_reason = f"the plant reported a crash: {self.plant_crash}"
                return
            if v.failsafe_text is not None:
                self.end_reason = f"the plant's failsafe: {v.failsafe_text}"
                return
            if stop_at is None and t < sc.duration_s and (err > max_err or v.tilt_rad > max_tilt):
                what = f"position error {err:.2f} m > {max_err:g} m" if err > max_err else \
                    f"tilt {math.degrees(v.tilt_rad):.1f} deg > {sc.criteria.max_tilt_deg:g} deg"
                self.experiment_end = f"{what} at t = {t:.2f} s (telemetry)"
                stop_at = t + EXTRA_PERIODS * period_s
            if stop_at is not None and t >= stop_at:
                self.end_reason = f"experiment crash criterion: {self.experiment_end}"
                return
            if t >= end_t:
                self.end_reason = f"duration reached ({sc.duration_s:g} s of mission time)"
                return
            why = self._child_dead()
            if why:
                raise NotFlown(f"{why} at mission time {t:.2f} s")
            if elapsed > wall_timeout:
                raise NotFlown(f"wall timeout: {wall_timeout:g} s passed at mission time {t:.2f} s of "
                               f"{sc.duration_s:g} (raise --wall-timeout)")
            if now - last_progress_wall > STALL_TIMEOUT_S:
                raise NotFlown(f"the flight stalled: no mission time progress for {STALL_TIMEOUT_S:g} s at "
                               f"t = {t:.2f} s" + (f"; last vehicle message: {gcs.newest_text(0)}"
                                                   if gcs.newest_text(0) else ""))

    def _end(self) -> None:
        """As configured; by default a forced disarm of the daemons we started (their records end there; the
        lockstep comparisons with simulate are cut at the duration) and a landing of a vehicle we connected to (a
        forced disarm in the air makes it fall, and a crashed plant stays crashed until it restarts)."""
        gcs = self.gcs
        assert gcs is not None
        action = self.opts.end_action
        if action is None:
            action = "disarm" if self.children is not None else "land"
        if action == "none":
            self.progress.message("left the vehicle as it is (--end-action disarm or land to end its flight)")
        with contextlib.suppress(GroundStationError, OSError):
            if action == "disarm":
                self.disarm_result = result_text(gcs.disarm(force=True, interruptible=False))
            elif action == "land":
                self.disarm_result = result_text(gcs.command(mavlink.MAV_CMD_NAV_LAND, interruptible=False))
            # the companion flushes its record when it sees the disarmed heartbeat (ours also get SIGTERM next,
            # which flushes too); a companion we did not start gets a moment for it
            gcs.pump(0.2 if self.children is not None else 1.0, interruptible=False)

    # ------------------------------------------------------------------------------------------------ verdict
    def _records(self) -> tuple[Path | None, Path | None]:
        if self.opts.connect:
            return self.opts.plant_record, self.opts.companion_record
        return self.out / "plant.csv", self.out / "companion.csv"

    def _judge(self) -> FlyOutcome:
        plant_csv, comp_csv = self._records()
        wall = (self.wall_end or 0.0) - (self.wall_start or 0.0)
        if plant_csv is None or comp_csv is None or not plant_csv.exists() or not comp_csv.exists():
            missing = [str(p) for p in (plant_csv, comp_csv) if p is not None and not p.exists()]
            return self._telemetry_outcome(wall, "no records" + (f" ({', '.join(missing)} missing)" if missing
                                                                 else " given (--plant-record/--companion-record)"))
        try:
            flight = load_stack_flight(self.sc, plant_csv, comp_csv)
            self._phase("read_and_judge_records")
        except ValueError as exc:
            return FlyOutcome(EXIT_NOT_FLOWN, f"the records cannot be read: {exc}", self.out)
        stats_path = self.out / "companion-stats.json"
        stats = json.loads(stats_path.read_text()) if stats_path.exists() else None
        flown_s = float(flight.data.t[-1])
        extra: dict[str, Any] = {
            "path": "stack",
            "clock": "real time" if self.opts.realtime else "lockstep",
            "wall_time_s": wall,
            "real_time_factor": flown_s / wall if wall > 0 else None,
            "end": self.end_reason,
            "final_row": flight.final_row,
            "plant_record_rows": flight.rows_recorded,
            "wall_phases_s": self.phases,
        }
        if stats is not None:
            extra["companion_clip_counts"] = stats.get("clip_counts")  # every update, the overrun included
            extra["companion_loop"] = stats.get("loop")
            extra["companion_link"] = stats.get("link")
            law = self.sc.controller.law_spec.name
            if stats.get(law) is not None:  # the law's report (aftc's), named as simulate's summary names it
                extra[law] = stats[law]
        plant_stats_path = self.out / "plant-stats.json"
        if plant_stats_path.exists():  # the vehicle's view: state -> command latency, missed deadlines
            plant_stats = json.loads(plant_stats_path.read_text())
            extra["plant_loop"] = plant_stats.get("loop")
            extra["plant_overruns"] = plant_stats.get("overruns")
            extra["plant_links"] = plant_stats.get("links")  # per link: rx_rejected_unsigned among them
        if self.plant_crash:
            extra["plant_crash_report"] = self.plant_crash
        storage = self._storage_failures()
        extra["records_complete"] = not storage
        if storage:  # a daemon's disk failed it in flight: the records stop early, the flight did not
            extra["storage_failures"] = storage
        if self.experiment_end:
            extra["telemetry_crash_check"] = self.experiment_end
        if flight.notes:
            extra["record_notes"] = flight.notes
        if self.exit_codes:
            extra["process_exit_codes"] = self.exit_codes
        if self.opts.connect:
            extra["connect"] = self.opts.connect
            extra["differs_from_simulate"] = start_difference(flight.data)
        summary = build_summary(self.sc, flight.acc, extra)
        write_flight_dir(self.out, flight.data, summary, plots=False)
        self._phase("write_csv_and_summary")
        plots = plots_module() if self.opts.plots else None
        if plots is not None:
            plots.plot_flight(flight.data, summary, self.out)
            self._phase("plots")
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
        if summary["completed"]:
            return FlyOutcome(EXIT_COMPLETED, "", self.out, summary, flight.data)
        if summary["crash"] is not None:
            return FlyOutcome(EXIT_CRASHED, "", self.out, summary, flight.data)
        if self.plant_crash:
            return FlyOutcome(EXIT_CRASHED, f"the plant reported '{self.plant_crash}', which the record cannot "
                              f"show: {'; '.join(flight.notes)}", self.out, summary, flight.data)
        return FlyOutcome(EXIT_NOT_FLOWN, f"the flight ended early: {self.end_reason}", self.out, summary,
                          flight.data)

    def _storage_failures(self) -> list[str]:
        """What the daemons told the ground of failed writes (their ``STORAGE_FAILED`` events, in words)."""
        v = self.gcs.view if self.gcs is not None else None
        return list(v.storage_reports) if v is not None else []

    def _telemetry_outcome(self, wall: float, why: str) -> FlyOutcome:
        """Without records (a vehicle we did not start): what the telemetry shows, marked as such."""
        v = self.gcs.view if self.gcs is not None else None
        flown = v.mission_time_s if v is not None else 0.0
        crashed = self.plant_crash is not None or self.experiment_end is not None
        summary = {
            "controller": self.sc.controller.law,
            "fault": self.sc.fault.as_dict(),
            "path": "connect (telemetry only)",
            "verdict_source": f"telemetry: {why}; no RMS or saturation figures without the records",
            "completed": (not crashed) and flown >= self.sc.duration_s,
            "crash": {"report": self.plant_crash or self.experiment_end} if crashed else None,
            "flown_s": min(flown, self.sc.duration_s),
            "duration_s": self.sc.duration_s,
            "end": self.end_reason,
            "wall_time_s": wall,
            "connect": self.opts.connect,
            "reached": v.reached if v is not None else [],
            "statustexts": [t for (_w, _s, t) in v.statustexts] if v is not None else [],
        }
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        code = EXIT_COMPLETED if summary["completed"] else EXIT_CRASHED if crashed else EXIT_NOT_FLOWN
        return FlyOutcome(code, "" if code != EXIT_NOT_FLOWN else f"the flight ended early: {self.end_reason}",
                          self.out, summary)


def fly(scenario: Scenario, opts: FlyOptions) -> FlyOutcome:
    """Fly ``scenario`` through the stack (checks the mission file before anything starts or is sent)."""
    try:
        items = scenario.mission_items()
    except ValueError as exc:
        return FlyOutcome(EXIT_NOT_FLOWN, str(exc), opts.out)
    if opts.end_action is not None and opts.end_action not in END_ACTIONS:
        return FlyOutcome(EXIT_NOT_FLOWN, f"end action {opts.end_action!r} is not known; allowed: "
                          f"{', '.join(END_ACTIONS)}", opts.out)
    return FlightRunner(scenario, opts).run(items)
