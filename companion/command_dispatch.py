"""The companion's commands: MQTT commands admitted by the gate and carried out, and the COMMAND_ACK owed to a
MAVLink command addressed to the companion (which takes its orders over MQTT only).

The daemon is reached through :class:`Host`, the few members a command needs.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Coroutine
from dataclasses import replace
from typing import Any, Protocol

from companion.command_auth import CommandAuth, Refusal
from companion.command_gate import CommandGate
from companion.commands import (
    ClearFault,
    Command,
    CommandError,
    Disarm,
    InjectFault,
    SetController,
    parse_command_fields,
)
from companion.config import CompanionConfig
from companion.lockstep import LockstepResponder
from companion.param_client import ParamClient
from companion.state_input import MeasuredState
from mavframe.dialect import mavlink
from quadlaws.controller import Controller, ControllerConfig
from quadrotor.fault import FAULT_CODE_BY_KIND
from quadrotor.mission import Schedule
from quadrotor.protocol import FORCE_DISARM_MAGIC

log = logging.getLogger("companion")


class Host(Protocol):
    cfg: CompanionConfig
    responder: LockstepResponder
    params: ParamClient
    last_state: MeasuredState | None

    @property
    def controller(self) -> Controller: ...

    @property
    def flying(self) -> bool: ...

    def event(self, kind: str, /, **fields: Any) -> None: ...

    def _send(self, msg: Any) -> None: ...

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> None: ...

    def _make_controller(self, config: ControllerConfig, schedule: Schedule) -> Controller: ...


class CommandDispatch:
    def __init__(self, host: Host) -> None:
        self.host = host
        cfg = host.cfg
        self.gate = CommandGate(rate=cfg.command_rate, burst=cfg.command_burst)
        prefix = cfg.mqtt.topic_prefix if cfg.mqtt is not None else "quadftc"
        self.auth = CommandAuth(f"{prefix}/{cfg.target_system}/cmd", start_us=time.time_ns() // 1000,
                                anonymous=cfg.mqtt is None or cfg.mqtt.anonymous,
                                allow_anonymous=cfg.allow_anonymous_commands, key=cfg.command_key,
                                allow_unsigned=cfg.allow_unsigned_commands, window_s=cfg.command_window_s)

    def announce_policy(self) -> None:
        """At start, once: say who may command. Every command refused (an anonymous session, or no key and no
        opt-out): an error event that says how to enable them. A lab-bench switch in effect: a warning that says
        what it gives away."""
        a, topic = self.auth, self.auth.topic
        if not a.session_trusted:
            self.host.event("error", source="mqtt", reason="anonymous",
                            message="MQTT commands disabled: this companion's broker session is anonymous, so every "
                                    f"command on {topic} will be refused; connect with a user name "
                                    "(mqtt://USER@host with --mqtt-password-file) or, on a lab bench, pass "
                                    "--mqtt-allow-anonymous-commands")
        elif not a.commands_enabled:
            self.host.event("error", source="mqtt", reason="unsigned",
                            message="MQTT commands disabled: this companion has no --command-key, so every command "
                                    f"on {topic} will be refused as unsigned; start it with --command-key and sign "
                                    "(quadftc command --command-key) or, on a lab bench, pass "
                                    "--mqtt-allow-unsigned-commands")
        if a.anonymous and a.allow_anonymous:
            log.warning("--mqtt-allow-anonymous-commands: the broker session is anonymous; commands are obeyed "
                        "from a broker that cannot say who sent them (a lab bench only)")
        if a.allow_unsigned:
            log.warning("--mqtt-allow-unsigned-commands: commands on %s are obeyed unsigned, so anyone the broker "
                        "lets publish there (or a broker that was misconfigured or taken) commands the vehicle: arm, "
                        "disarm, faults, the control law; a lab bench only, give --command-key anywhere else", topic)

    def _intent(self, cmd: Command) -> Refusal | None:
        """Dangerous commands need the operator's explicit ``"force": true`` (a forced disarm has carried it
        always; an unforced one goes to the vehicle, which refuses it in the air)."""
        if isinstance(cmd, InjectFault) and not cmd.force:
            return Refusal("needs_force", 'refused: inject_fault fails a motor of the vehicle; it needs "force": true')
        if isinstance(cmd, SetController) and not cmd.force and self.host.flying:
            return Refusal("needs_force", 'refused: switching the control law in flight needs "force": true')
        return None

    def _refuse(self, message: str, **fields: Any) -> None:
        """A command refused: an ``error`` event while the gate's event bucket allows, else only counted."""
        suppressed = self.gate.announce(time.monotonic())
        if suppressed is None:
            return
        if suppressed:
            fields["suppressed"] = suppressed  # refusals since the last event that were not announced
        self.host.event("error", source="command", message=message, **fields)

    def on_command(self, payload: bytes) -> None:
        h, gate = self.host, self.gate
        gate.counters.received += 1
        try:
            cmd, ident, fields = parse_command_fields(payload)
        except CommandError as exc:
            gate.counters.malformed += 1
            self._refuse(str(exc), reason="malformed", payload=payload[:200].decode("utf-8", "replace"))
            return
        name = type(cmd).__name__
        refusal = self.auth.check(payload, fields, time.time_ns() // 1000) or self._intent(cmd)
        if refusal is not None:
            setattr(gate.counters, refusal.reason, getattr(gate.counters, refusal.reason) + 1)
            self._refuse(f"{fields['cmd']}: {refusal.message}", reason=refusal.reason, id=ident)
            return
        if isinstance(cmd, (InjectFault, ClearFault)) and h.params.busy:
            gate.counters.busy += 1
            self._refuse(f"{name}: refused, {h.params.pending} parameter commands are still waiting for the "
                         "vehicle", reason="busy", id=ident)
            return
        if not gate.admit(time.monotonic()):
            self._refuse(f"{name}: refused, more than {h.cfg.command_rate:g} commands per second (burst "
                         f"{h.cfg.command_burst:g})", reason="rate_limited", id=ident)
            return
        try:
            if isinstance(cmd, InjectFault):
                onset = cmd.onset_s if cmd.onset_s is not None else (h.last_state.t if h.last_state else 0.0)
                values = {"SIM_FAULT_KIND": float(FAULT_CODE_BY_KIND[cmd.kind]), "SIM_FAULT_GAMMA": cmd.gamma,
                          "SIM_FAULT_T": onset, "SIM_FAULT_MOT": float(cmd.motor)}
                if cmd.ramp_s or cmd.level:  # only then: a vehicle without these parameters still takes the rest
                    values = {"SIM_FAULT_RAMP": cmd.ramp_s, "SIM_FAULT_LEVEL": cmd.level, **values}
                h._spawn(h.params.submit(values, "fault_injected", ident))
            elif isinstance(cmd, ClearFault):
                h._spawn(h.params.submit({"SIM_FAULT_MOT": 0.0}, "fault_cleared", ident))
            elif isinstance(cmd, SetController):
                self.switch_controller(cmd.law, cmd.pid_preset, ident)
            elif isinstance(cmd, Disarm):
                self.send_command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0,
                                       float(FORCE_DISARM_MAGIC) if cmd.force else 0.0)
                h.event("disarm_requested", force=cmd.force, id=ident)
        except (ValueError, OSError) as exc:
            h.event("error", source="command", message=str(exc), id=ident)

    def switch_controller(self, law: str, pid_preset: str | None = None, ident: object = None) -> None:
        h = self.host
        old = h.controller.config
        # A gains file belongs to the law it was given for; the new law reads its own.
        config = replace(old, law=law, pid_preset=pid_preset or old.pid_preset,
                         gains=old.gains if law == old.law else None)
        new = h._make_controller(config, h.controller.schedule)  # raises ValueError for a bad preset
        new.set_schedule(h.controller.schedule, h.controller.shift_s)
        if h.flying:
            h.responder.request_switch(new)
        else:
            h.responder.controller = new
        self.request_esc_stream()
        h.event("controller_switched", law=law, pid_preset=config.pid_preset, previous=old.law,
                in_flight=h.flying, bumpless=h.flying, id=ident)

    def request_esc_stream(self) -> None:
        """A law that reads the ESCs asks the vehicle for ESC_TELEMETRY_1_TO_4 at its sampling period."""
        period_us = int(getattr(self.host.controller, "esc_period_us", 0) or 0)
        if period_us > 0:  # the law declares an ESC period (quadlaws.law: esc_period_us)
            self.send_command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                   float(mavlink.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4), float(period_us))

    def send_command_long(self, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        cfg = self.host.cfg
        self.host._send(mavlink.MAVLink_command_long_message(cfg.target_system, cfg.target_component, command, 0,
                                                             *p))

    def refuse_mavlink_command(self, msg: Any) -> None:
        """A command addressed to this component (a ground station reaches it through the vehicle's routing) gets
        the COMMAND_ACK the command protocol owes it, so the sender stops retrying: UNSUPPORTED, since the companion
        takes its orders over MQTT. Commands for the vehicle are the vehicle's to answer."""
        self.host._send(mavlink.MAVLink_command_ack_message(int(msg.command), mavlink.MAV_RESULT_UNSUPPORTED, 0, 0,
                                                            msg.get_srcSystem(), msg.get_srcComponent()))
        self.host.event("command_refused", command=int(msg.command),
                        sender=[msg.get_srcSystem(), msg.get_srcComponent()])
