"""The companion daemon: vehicle state in, motor commands out, mission following, MQTT telemetry and commands.

One asyncio loop owns everything (``async with`` for the link, the record and the broker connection; every task
is cancelled and awaited at shutdown). The control path runs inside the link's datagram callback: state decoded
-> lockstep rules -> controller -> ``HIL_ACTUATOR_CONTROLS`` sent, with no await in between, so nothing else
(MQTT, downloads, telemetry) can make an answer wait for more than one callback.

The pieces, each its own module: the session with the vehicle (link up/lost, armed, mission synced, flying,
resume) is the state machine :class:`companion.session.Session`, fed here with what the link hears and carried
out here; the mission copy :mod:`companion.mission_sync`; the parameter client :mod:`companion.param_client`;
``STATUSTEXT`` as events :mod:`companion.vehicle_events`; MQTT commands :mod:`companion.command_dispatch`.

What the companion watches on the vehicle (documented in docs/companion.md):
- ``HEARTBEAT`` of the target system/component: armed (``MAV_MODE_FLAG_SAFETY_ARMED``) and PX4 custom mode
  AUTO.MISSION; both together (and a downloaded mission) mean "fly". No heartbeat for ``link_timeout_s`` means
  the vehicle is lost; the next heartbeat is a (re)connection.
- Mission download (the vehicle owns the mission and its progress): at every (re)connection, at every arming
  (so the mission flown is always the one on the vehicle when it was armed; until it is in, the answers say
  "not flying" and a lockstep plant waits), when ``MISSION_CURRENT.total`` differs from the mission held, when a
  ``MISSION_ACK`` arrives outside a download, and when the vehicle's event ``MISSION_ACCEPTED`` says it took an
  upload.
- ``MISSION_ITEM_REACHED``, ``STATUSTEXT``, the vehicle's events (crash, failsafe, fault onset, ...: their code, in
  ``NAMED_VALUE_INT``), ``PARAM_VALUE``, ``COMMAND_ACK``: passed on as MQTT events.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import json
import logging
import math
import os
import signal
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from companion.command_dispatch import CommandDispatch
from companion.config import CompanionConfig, CompanionConfigError
from companion.link import MavLink
from companion.lockstep import N_CONTROLS, LockstepResponder
from companion.mission_sync import MissionSync, placeholder_schedule
from companion.mqtt_bridge import MqttBridge
from companion.param_client import ParamClient
from companion.record import FlightRecord
from companion.session import Do, Effect, Event, Session
from companion.state_input import STATE_MESSAGES, MeasuredState, StateAssembler
from companion.stats import LoopStats
from companion.task_stop import cancel_until_done
from companion.telemetry import telemetry_sample
from companion.vehicle_events import VehicleEvents
from mavframe import param_value as param_wire
from mavframe.dialect import ARMED, COMPANION_COMPONENT_ID, LOCKSTEP_FLAG, mavlink
from mavframe.statustext import STATUSTEXT_LEN, text_field
from mavframe.vehicle_events import event_message
from quadlaws.controller import Controller, ControllerConfig
from quadrotor.airframe import load_airframe
from quadrotor.mission import Schedule
from quadrotor.protocol import VehicleEvent
from quadrotor.storage import describe
from quadrotor.wire import decode_hil, encode_hil

__all__ = ["Companion", "CompanionConfig", "CompanionConfigError"]

log = logging.getLogger("companion")

RECORD_FLUSH_S = 0.25


class Companion:
    def __init__(self, cfg: CompanionConfig) -> None:
        self.cfg = cfg
        self.airframe = load_airframe(cfg.airframe)
        self.dt = cfg.period_us * 1e-6
        self.stats = LoopStats(self.dt)
        self.assembler = StateAssembler(cfg.state_source, cfg.home)
        self.responder = LockstepResponder(self._make_controller(cfg.controller, placeholder_schedule()), self.stats)
        self.link: MavLink | None = None
        self.mqtt: MqttBridge | None = None
        self.stop_event = asyncio.Event()
        self.session = Session(link_timeout_s=cfg.link_timeout_s)
        self.mission = MissionSync(cfg.home)
        self.params = ParamClient(self._send, cfg.target_system, cfg.target_component, self.event)
        self.commands = CommandDispatch(self)
        self.vehicle_events = VehicleEvents(self.event, lambda: self.mission.want("the vehicle accepted a mission"))
        # POSITION_TARGET_LOCAL_NED of the vehicle (time_boot_ms, position, velocity, yaw; ENU): the set-point of
        # the state with that time (sitl_plant/navigator.py)
        self._target: tuple[int, np.ndarray, np.ndarray, float] | None = None
        # last state and what went back
        self.last_state: MeasuredState | None = None
        self._last_state_wall = 0.0
        self._answered_at = -math.inf  # perf_counter of the last answer sent
        self._tasks: set[asyncio.Task[Any]] = set()
        self._aftc_status: tuple[int, int] = (0, 0)
        self.storage_failures: list[dict[str, Any]] = []

    @property
    def flying(self) -> bool:
        return self.session.flying

    # ------------------------------------------------------------------------------------------------ setup
    def _make_controller(self, config: ControllerConfig, schedule: Schedule) -> Controller:
        return Controller(self.airframe, schedule, config, dt=self.dt)

    def warm_up(self) -> None:
        """Run the compiled kernels once (numba loads or compiles them on first call), so the first state of a
        flight is not answered hundreds of milliseconds late."""
        ctl = self._make_controller(self.controller.config, placeholder_schedule())
        xm = np.zeros(12)
        xm[10] = 0.01
        ctl.update(0.0, xm)
        StateAssembler("standard", self.cfg.home).feed_values(0, (0.0,) * 6, (0.0,) * 6)
        if self.cfg.state_source == "hil":
            decode_hil(encode_hil(np.zeros(12), self.cfg.home), self.cfg.home)
        self.stats.reset_compute()

    @property
    def controller(self) -> Controller:
        return self.responder.controller

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self.stop_event.set)
        self.warm_up()
        # what is loaded now lives as long as the process: frozen, a full collection in flight no longer walks it
        gc.collect()
        gc.freeze()
        try:
            async with contextlib.AsyncExitStack() as stack:
                if self.cfg.record:
                    self.responder.record = stack.enter_context(FlightRecord(self.cfg.record,
                                                                             self._storage_failed))
                link = MavLink(self.cfg.connect, self.cfg.target_system, COMPANION_COMPONENT_ID, self._on_message,
                               vehicle_system=self.cfg.target_system, fast_messages=STATE_MESSAGES,
                               on_frame=self._on_frame, signing_key=self.cfg.signing_key,
                               vehicle_component=self.cfg.target_component)
                self.link = await stack.enter_async_context(link)
                self.mission.attach(self.link.send, self.cfg.target_system, self.cfg.target_component)
                if self.cfg.mqtt is not None:
                    self.mqtt = MqttBridge(self.cfg.mqtt, self.cfg.target_system, self.commands.on_command)
                    self.commands.announce_policy()
                log.info("companion on %s (%s, %s state, %g Hz), waiting for system %d", self.cfg.connect,
                         self.cfg.controller.law, self.cfg.state_source, self.cfg.rate_hz, self.cfg.target_system)
                async with asyncio.TaskGroup() as tg:
                    workers = [tg.create_task(self._heartbeat_loop()), tg.create_task(self.mission.run(
                        lambda: self.session.link_up, self._mission_synced, self.event)),
                               tg.create_task(self._record_flush_loop())]
                    if self.mqtt is not None:
                        workers.append(tg.create_task(self.mqtt.run()))
                        workers.append(tg.create_task(self._telemetry_loop()))
                    await self.stop_event.wait()
                    await self._shutdown()
                    if await cancel_until_done([*workers, *self._tasks]):
                        # a task that outlived every cancellation (logged with its stack) would keep the TaskGroup
                        # and so the process alive past SIGTERM; the motors are at zero and the record flushed, so
                        # end here rather than be killed
                        self._write_stats()
                        logging.shutdown()
                        os._exit(0)
        finally:
            for sig in (signal.SIGTERM, signal.SIGINT):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.remove_signal_handler(sig)
            self._write_stats()

    async def _shutdown(self) -> None:
        """Motors to zero first, then the record and the last events out."""
        self.session.stop()
        st = self.last_state
        self._send_controls(st.t_us if st is not None else 0, (0.0,) * N_CONTROLS, 0)
        self._flush_record()
        self.event("stopping", **self.stats.as_dict())
        if self.mqtt is not None:
            await self.mqtt.flush()
        log.info("stopped: %s", json.dumps(self.stats.as_dict()))

    def _flush_record(self) -> None:
        self.responder.record_pending()
        if self.responder.record is not None:
            self.responder.record.flush()

    def _write_stats(self) -> None:
        if not self.cfg.stats_path:
            return
        data: dict[str, Any] = {"loop": self.stats.as_dict(), "stale_states": self.responder.stale,
                                "downloads": self.mission.downloads, "switches": self.responder.switch_log,
                                "clip_counts": self.controller.clip_counts}
        report = getattr(self.controller, "aftc_report", None)
        if report is not None:
            data[self.controller.law.name] = report  # the law's findings, as simulate's summary names them
        if self.link is not None:
            data["link"] = asdict(self.link.stats)
        if self.mqtt is not None:
            data["mqtt"] = asdict(self.mqtt.stats)
            data["commands"] = asdict(self.commands.gate.counters)
        data["storage_failures"] = self.storage_failures
        try:
            Path(self.cfg.stats_path).write_text(json.dumps(data, indent=2) + "\n")
        except OSError as exc:  # the disk that failed the record may fail this too: the exit stays clean
            log.error("--stats %s cannot be written: %s", self.cfg.stats_path, describe(exc))

    def _storage_failed(self, record: FlightRecord, error: str) -> None:
        """The record's disk failed it: the controller flies on; MQTT and the ground (through the vehicle's
        routing) are told once."""
        st = self.last_state
        t = st.t if st is not None else 0.0
        self.storage_failures.append({"output": "record", "path": str(record.path), "error": error, "t": t})
        self.event("storage_error", output="record", path=str(record.path), error=error)
        if self.link is not None:
            text = f"storage: companion record: {error}"[:STATUSTEXT_LEN]
            self.link.send(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL, text.encode(), 0, 0))
            self.link.send(event_message(mavlink, VehicleEvent.STORAGE_FAILED, round(t * 1000)))

    def _spawn(self, coro: Any) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    # ------------------------------------------------------------------------------------------------ events
    def event(self, kind: str, /, **fields: Any) -> None:
        # positional-only: events carry a field called "name" (param_value)
        st = self.last_state
        payload = {"event": kind, "t": st.t if st is not None else None, "wall_time": time.time(), **fields}
        level = logging.WARNING if kind in ("error", "crash", "failsafe", "storage_error") else logging.INFO
        log.log(level, "event %s %s", kind, {k: v for k, v in fields.items()})
        if self.mqtt is not None:
            try:
                self.mqtt.publish_event(payload)
            except (TypeError, ValueError):  # a non-finite number: publish what can be published
                self.mqtt.publish_event({"event": kind, "wall_time": time.time(), "detail": repr(fields)})

    # ------------------------------------------------------------------------------------------------ MAVLink in
    def _send(self, msg: Any) -> None:
        if self.link is not None:
            self.link.send(msg)

    def _on_frame(self, msgid: int, sysid: int, values: tuple[Any, ...], t_recv: float) -> None:
        """A state message decoded by the link's fast path (a datagram of state messages only)."""
        if sysid != self.cfg.target_system:
            return
        state = self.assembler.feed_wire(msgid, values)
        if state is not None:
            self._on_state(state, t_recv)

    def _on_message(self, msg: Any, t_recv: float) -> None:
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT") and msg.target_system == self.cfg.target_system \
                and msg.target_component == COMPANION_COMPONENT_ID:
            self.commands.refuse_mavlink_command(msg)
            return
        if msg.get_srcSystem() != self.cfg.target_system:
            return
        if kind in ("ATTITUDE", "LOCAL_POSITION_NED", "HIL_STATE_QUATERNION"):
            state = self.assembler.feed(msg)
            if state is not None:
                self._on_state(state, t_recv)
            return
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() == self.cfg.target_component and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID \
                    and self.link is not None and self.link.adopt_vehicle_address(self.cfg.link_timeout_s):
                self._apply(self.session.heartbeat(
                    time.monotonic(), self.link.vehicle_addr, bool(msg.base_mode & ARMED), int(msg.custom_mode),
                    system=self.cfg.target_system, autopilot=int(msg.autopilot), vehicle_type=int(msg.type)))
            return
        if self.mission.feed(msg):
            return
        if kind == "POSITION_TARGET_LOCAL_NED":
            self._on_target(msg)
        elif kind == "MISSION_CURRENT":
            self.mission.on_mission_current(int(msg.seq), int(msg.total))
        elif kind == "ESC_TELEMETRY_1_TO_4":
            # given to the next controller update (the plant sends it after a period's physics, before its state)
            self.responder.esc_pending = np.array(msg.rpm[:4], dtype=float)
        elif kind == "MISSION_ITEM_REACHED":
            self.event("mission_item_reached", seq=int(msg.seq))
            if not self.flying:  # the vehicle runs a mission (lockstep: its time waits for our first armed answer)
                self.session.mission_step_seen(time.monotonic())
        elif kind == "MISSION_ACK":
            self.mission.want("MISSION_ACK outside a download")
        elif kind == "STATUSTEXT":
            self.vehicle_events.on_statustext(msg)
        elif kind == "NAMED_VALUE_INT":
            self.vehicle_events.on_named_value_int(msg)
        elif kind == "PARAM_VALUE":
            name = text_field(msg.param_id)
            value = param_wire.decode(msg.param_value, msg.param_type)  # PX4: integer parameters byte-wise
            self.params.feed(name, value)
            self.event("param_value", name=name, value=value)
        elif kind == "COMMAND_ACK":
            self.event("command_ack", command=int(msg.command), result=int(msg.result))

    def _on_target(self, msg: Any) -> None:
        vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.yaw)
        if not all(math.isfinite(v) for v in vals):
            return
        pos = np.array([msg.y, msg.x, -msg.z])  # NED -> ENU
        vel = np.array([msg.vy, msg.vx, -msg.vz])
        y = math.pi / 2.0 - msg.yaw
        self._target = (int(msg.time_boot_ms), pos, vel, math.atan2(math.sin(y), math.cos(y)))

    def _setpoint_for(self, state: MeasuredState) -> tuple[np.ndarray, np.ndarray, float] | None:
        tg = self._target
        if tg is None or tg[0] != state.t_us // 1000:
            return None
        return tg[1], tg[2], tg[3]

    # ------------------------------------------------------------------------------------------------ session
    def _apply(self, effects: list[Effect]) -> None:
        """Carry out what the session decided, in its order."""
        for e in effects:
            if isinstance(e, Event):
                self.event(e.name, **e.fields)
            elif e is Do.DOWNLOAD:
                self.mission.want(self.session.download_reason)
            elif e is Do.REQUEST_VEHICLE_PARAMS:
                self.commands.request_esc_stream()
                self.params.request_fault_params()  # telemetry knows the vehicle's fault
            elif e is Do.FLUSH_RECORD:
                self._flush_record()
            elif e is Do.START:
                self.responder.start_mission()
                self._aftc_status = (0, 0)
                self.event("mission_started", controller=self.controller.config.law)
                # The plant sends the first state of a mission just before the heartbeat that says AUTO.MISSION;
                # answer it now instead of after the plant's resend timeout.
                st = self.last_state
                if st is not None and st.t_us == 0 and time.monotonic() - self._last_state_wall < 0.2:
                    self._on_state(st, time.perf_counter())
            elif e is Do.RESUME:
                # Back after lost heartbeats, the same vehicle armed in the same mission: the controller, its
                # integrators and the record carry on. (A vehicle that restarted the mission sends t = 0, and the
                # lockstep rules then start the controller from zero.)
                self.event("mission_resumed", controller=self.controller.config.law, t_us=self.responder.last_t_us)
                # the vehicle waits on (lockstep) or keeps sending its newest state: answer it now
                st = self.last_state
                if st is not None and time.monotonic() - self._last_state_wall < 0.2:
                    self._on_state(st, time.perf_counter())

    def _mission_synced(self, schedule: Schedule, changed: bool) -> None:
        if changed or not self.mission.items:
            self.controller.set_schedule(schedule)
        self._apply(self.session.mission_synced(changed))

    def _on_state(self, state: MeasuredState, t_recv: float) -> None:
        if not self.flying:
            self._notice_mission_start(state)
        self.last_state = state
        self._last_state_wall = time.monotonic()
        answer = self.responder.answer(state, self.flying, self._setpoint_for(state), self._resume_item)
        if answer is None:
            return
        controls, mode = answer
        self._send_controls(state.t_us, controls, mode)
        t_sent = time.perf_counter()
        self.stats.add_answer(t_sent - t_recv)
        poll = self.cfg.poll_s
        # Poll for the next state only while states follow answers within the poll time (lockstep). In real time
        # a state comes once a period; spinning for it measurably bought nothing on this VM (see docs/companion.md).
        if poll > 0 and self.link is not None and mode and t_recv - self._answered_at < poll:
            self.link.poll_until(t_sent + poll)
        self._answered_at = t_sent
        self.responder.record_pending()
        if mode:
            self._check_fault_detection()

    def _resume_item(self) -> int:
        return self.mission.current[0]

    def _notice_mission_start(self, state: MeasuredState) -> None:
        """Mission time advancing means the vehicle steps a mission (before the first one every state says 0, after
        one its last time); not flying meanwhile, the heartbeat that said so may have been lost."""
        prev = self.last_state
        now = time.monotonic()
        if prev is not None and state.t_us > prev.t_us:
            self.session.mission_step_seen(now)
        if self.link is not None and self.session.heartbeat_request_due(now):
            log.info("no HEARTBEAT since the vehicle began the mission %.0f ms ago: requesting one (%d)",
                     (now - (self.session.start_seen_at or now)) * 1e3, self.session.heartbeat_requests)
            self.link.send(mavlink.MAVLink_command_long_message(
                self.cfg.target_system, self.cfg.target_component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0))

    def _check_fault_detection(self) -> None:
        """Law aftc: announce a change of its fault detection / reconfiguration (event + STATUSTEXT)."""
        status = getattr(self.controller, "aftc_status", (0, 0))
        if status == self._aftc_status:
            return
        self._aftc_status = status
        motor, mode = status
        report = getattr(self.controller, "aftc_report", None) or {}
        detected = report.get("detected") or {}
        self.event("fault_detected", **{"motor": motor, **detected, "mode": report.get("mode", mode)})
        if motor:
            cap = detected.get("cap_w2", float("nan"))
            text = f"AFTC: motor {motor} cap {cap:.0f} {report.get('mode', mode)}"[:STATUSTEXT_LEN]
            self._send(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, text.encode(), 0, 0))

    def _send_controls(self, t_us: int, controls: tuple[float, ...], mode: int) -> None:
        if self.link is not None:
            self.link.send_actuator_controls(t_us, controls, mode, LOCKSTEP_FLAG)

    # ------------------------------------------------------------------------------------------------ tasks
    async def _heartbeat_loop(self) -> None:
        """Our own 1 Hz HEARTBEAT (an onboard controller) and the vehicle-lost watchdog."""
        while True:
            self._send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                         mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                         mavlink.MAV_STATE_ACTIVE, 3))
            self._apply(self.session.watchdog(time.monotonic()))
            await asyncio.sleep(min(1.0, self.cfg.link_timeout_s / 3.0))

    async def _record_flush_loop(self) -> None:
        """The record reaches the disk within RECORD_FLUSH_S whatever happens: a ground station reading it after the
        flight (``quadftc fly --connect``) must not depend on our hearing the disarm over a lossy link."""
        while True:
            await asyncio.sleep(RECORD_FLUSH_S)
            self._flush_record()

    async def _telemetry_loop(self) -> None:
        period = 1.0 / self.cfg.telemetry_rate_hz
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            next_t += period
            now = loop.time()
            if next_t < now:  # a stall: do not burst to catch up
                next_t = now + period
            await asyncio.sleep(next_t - now)
            if self.mqtt is not None and self.mqtt.connected and self.last_state is not None:
                try:
                    self.mqtt.publish_telemetry(self.telemetry())
                except ValueError:  # a non-finite value (a diverged state): skip this sample
                    pass
                except Exception:  # telemetry is never worth the daemon: log, skip the sample, carry on
                    log.exception("telemetry sample")

    def telemetry(self) -> dict[str, Any]:
        st = self.last_state
        assert st is not None
        return telemetry_sample(st, self.responder.output, self.controller, self.airframe.w2_max,
                                self.params.fault, self._aftc_status, self.session, self.mission, self.stats)
