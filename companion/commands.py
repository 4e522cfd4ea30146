"""The JSON commands taken on ``quadftc/<sysid>/cmd``, validated before anything acts on them.

A command that does not validate raises :class:`CommandError` naming the bad field and what is allowed; the daemon
turns it into an ``error`` event and changes nothing else. See docs/companion.md for the schema.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from mavframe.command_signature import SIGNATURE_FIELDS
from quadlaws.registry import get_law, law_names
from quadrotor.fault import FAULT_KIND_BY_CODE

FAULT_KINDS = tuple(FAULT_KIND_BY_CODE.values())  # the plant's one fault model (quadrotor.fault)
COMMANDS = ("inject_fault", "clear_fault", "set_controller", "disarm")
MAX_PAYLOAD = 4096
# A command is one flat object; its "id" may hold a little structure. json.loads recurses once per array or object,
# and a few thousand "[" in 4 KB raise RecursionError: counted before parsing, so that never happens.
MAX_CONTAINERS = 16


class CommandError(ValueError):
    pass


@dataclass(frozen=True)
class InjectFault:
    motor: int
    gamma: float
    onset_s: float | None  # None: now (the current mission time)
    kind: str = "hard-over"
    ramp_s: float = 0.0  # the fault develops over this long (SIM_FAULT_RAMP)
    level: float = 0.0  # kind stuck: the speed it turns at, fraction of w2max (SIM_FAULT_LEVEL)
    force: bool = False  # the operator's explicit intent: a fault is never injected without it


@dataclass(frozen=True)
class ClearFault:
    pass


@dataclass(frozen=True)
class SetController:
    law: str
    pid_preset: str | None = None
    force: bool = False  # the operator's explicit intent: needed to switch the law in flight


@dataclass(frozen=True)
class Disarm:
    force: bool = False


Command = InjectFault | ClearFault | SetController | Disarm


def _number(d: dict[str, Any], key: str, lo: float, hi: float) -> float:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise CommandError(f"{key} = {v!r} must be a finite number in [{lo:g}, {hi:g}]")
    if not lo <= float(v) <= hi:
        raise CommandError(f"{key} = {v!r} is out of range; allowed [{lo:g}, {hi:g}]")
    return float(v)


def _only(d: dict[str, Any], allowed: set[str]) -> None:
    extra = sorted(set(d) - allowed - {"cmd", "id"} - SIGNATURE_FIELDS)  # the signature is companion.command_auth's
    if extra:
        raise CommandError(f"unknown field(s) {', '.join(extra)} for {d['cmd']!r}; allowed: "
                           f"{', '.join(sorted(allowed)) or 'none'}")


def parse_command(payload: bytes | str) -> tuple[Command, object]:
    """(command, the request's optional ``id``, echoed in the answer event)."""
    cmd, ident, _ = parse_command_fields(payload)
    return cmd, ident


def parse_command_fields(payload: bytes | str) -> tuple[Command, object, dict[str, Any]]:
    """As :func:`parse_command`, with the JSON object too (its signature fields are checked by the caller)."""
    if isinstance(payload, str):
        payload = payload.encode("utf-8", "surrogatepass")
    if len(payload) > MAX_PAYLOAD:
        raise CommandError(f"command of {len(payload)} bytes is too long; allowed {MAX_PAYLOAD}")
    containers = payload.count(b"[") + payload.count(b"{")
    if containers > MAX_CONTAINERS:
        raise CommandError(f"command has {containers} '[' or '{{'; allowed {MAX_CONTAINERS} (one flat JSON object)")
    try:
        text = payload.decode("utf-8")
    except UnicodeDecodeError:
        raise CommandError("command is not UTF-8 text") from None
    try:
        d = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise CommandError(f"command is not valid JSON: {exc}") from None
    if not isinstance(d, dict):
        raise CommandError(f"command must be a JSON object, got {type(d).__name__}")
    cmd, ident = _command(d)
    return cmd, ident, d


def _command(d: dict[str, Any]) -> tuple[Command, object]:
    cmd = d.get("cmd")
    if cmd not in COMMANDS:
        raise CommandError(f"cmd = {cmd!r} is not known; allowed: {', '.join(COMMANDS)}")
    ident = d.get("id")
    if cmd == "inject_fault":
        _only(d, {"motor", "gamma", "onset_s", "kind", "ramp_s", "level", "force"})
        for key in ("motor", "gamma"):
            if key not in d:
                raise CommandError(f"inject_fault needs {key!r}")
        m = d["motor"]
        if isinstance(m, bool) or not isinstance(m, int) or m not in (1, 2, 3, 4):
            raise CommandError(f"motor = {m!r} is out of range; allowed 1, 2, 3, 4")
        gamma = _number(d, "gamma", 0.0, 1.0)
        onset = _number(d, "onset_s", 0.0, 1e6) if d.get("onset_s") is not None else None
        kind = d.get("kind", "hard-over")
        if kind not in FAULT_KINDS:
            raise CommandError(f"kind = {kind!r} is not known; allowed: {', '.join(FAULT_KINDS)}")
        ramp = _number(d, "ramp_s", 0.0, 1e6) if d.get("ramp_s") is not None else 0.0
        level = _number(d, "level", 0.0, 1.0) if d.get("level") is not None else 0.0
        return InjectFault(m, gamma, onset, kind, ramp, level, _force(d)), ident
    if cmd == "clear_fault":
        _only(d, set())
        return ClearFault(), ident
    if cmd == "set_controller":
        _only(d, {"law", "pid_preset", "force"})
        law = d.get("law")
        # Registered laws only: a file path from the broker would let any client run code on the companion.
        if not isinstance(law, str) or law not in law_names():
            raise CommandError(f"law = {law!r} is not known; allowed: {', '.join(law_names())}")
        try:
            get_law(law)
        except ValueError as exc:
            raise CommandError(f"law = {law!r} does not load: {exc}") from None
        preset = d.get("pid_preset")
        if preset is not None and not isinstance(preset, str):
            raise CommandError(f"pid_preset = {preset!r} must be a string")
        return SetController(law, preset, _force(d)), ident
    _only(d, {"force"})
    return Disarm(_force(d)), ident


def _force(d: dict[str, Any]) -> bool:
    force = d.get("force", False)
    if not isinstance(force, bool):
        raise CommandError(f"force = {force!r} must be true or false")
    return force
