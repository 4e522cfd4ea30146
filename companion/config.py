"""The companion's configuration: one frozen dataclass, checked when made (a bad value is one line naming it)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from companion.command_auth import DEFAULT_WINDOW_S
from companion.mqtt_bridge import MqttConfig
from quadlaws.controller import ControllerConfig
from quadrotor.geodetic import Home
from quadrotor.wire import STATE_SOURCES

DEFAULT_CONNECT = "udpin:0.0.0.0:14540"


class CompanionConfigError(ValueError):
    pass


@dataclass(frozen=True)
class CompanionConfig:
    connect: str = DEFAULT_CONNECT
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    airframe: str = "paper"  # the nominal model the controller knows
    state_source: str = "standard"
    target_system: int = 1
    target_component: int = 1
    home: Home = field(default_factory=Home)
    rate_hz: float = 250.0
    record: str | None = None
    stats_path: str | None = None
    mqtt: MqttConfig | None = None
    telemetry_rate_hz: float = 20.0
    link_timeout_s: float = 3.0
    signing_key: bytes | None = None  # MAVLink 2 signing on the vehicle link (the plant's --companion-signing-key)
    command_rate: float = 10.0  # MQTT commands that act: per second, sustained (token bucket)
    command_burst: float = 20.0  # and at most this many at once
    command_key: bytes | None = None  # MQTT commands must be signed with it (mavframe.command_signature)
    command_window_s: float = DEFAULT_WINDOW_S  # a signed command's ts within +-this of our clock
    allow_anonymous_commands: bool = False  # an anonymous broker session's commands are refused unless this is set
    allow_unsigned_commands: bool = False  # without command_key every command is refused unless this is set
    # Lockstep: after an answer, read the socket without sleeping for this long (see MavLink.poll_until); 0 = never.
    # Only while states follow answers that fast, so a real-time flight (a state every period) never polls.
    poll_s: float = 0.002

    def __post_init__(self) -> None:
        if self.state_source not in STATE_SOURCES:
            raise CompanionConfigError(f"state source {self.state_source!r} is not known; allowed: "
                                       f"{', '.join(STATE_SOURCES)}")
        if not 1 <= self.target_system <= 255:
            raise CompanionConfigError(f"target system {self.target_system} is out of range; allowed 1-255")
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 10000.0):
            raise CompanionConfigError(f"control rate {self.rate_hz!r} Hz is out of range; allowed [1, 10000]")
        period_us = 1e6 / self.rate_hz
        if abs(period_us - round(period_us)) > 1e-9:
            raise CompanionConfigError(f"control rate {self.rate_hz!r} Hz gives a period of {period_us} us; it must "
                                       "be a whole number of microseconds (e.g. 100, 200, 250, 400, 500, 1000 Hz)")
        if not (math.isfinite(self.telemetry_rate_hz) and 0.1 <= self.telemetry_rate_hz <= 1000.0):
            raise CompanionConfigError(f"telemetry rate {self.telemetry_rate_hz!r} Hz is out of range; "
                                       "allowed [0.1, 1000]")
        if not self.link_timeout_s > 0:
            raise CompanionConfigError(f"link timeout {self.link_timeout_s!r} s must be > 0")
        if not (math.isfinite(self.command_rate) and 0.01 <= self.command_rate <= 1000.0):
            raise CompanionConfigError(f"command rate {self.command_rate!r} per second is out of range; allowed "
                                       "[0.01, 1000]")
        if not (math.isfinite(self.command_burst) and 1.0 <= self.command_burst <= 1000.0):
            raise CompanionConfigError(f"command burst {self.command_burst!r} is out of range; allowed [1, 1000]")
        if not (math.isfinite(self.command_window_s) and 0.1 <= self.command_window_s <= 3600.0):
            raise CompanionConfigError(f"command window {self.command_window_s!r} s is out of range; allowed "
                                       "[0.1, 3600]")
        if self.command_key is not None and len(self.command_key) != 32:
            raise CompanionConfigError("command key must be 32 bytes (companion --command-key parses its forms)")
        if self.command_key is not None and self.allow_unsigned_commands:
            raise CompanionConfigError("--command-key and --mqtt-allow-unsigned-commands contradict each other: with "
                                       "a command key every command must be signed")
        if not (math.isfinite(self.poll_s) and 0.0 <= self.poll_s <= 0.1):
            raise CompanionConfigError(f"poll time {self.poll_s * 1e3!r} ms is out of range; allowed [0, 100]")

    @property
    def period_us(self) -> int:
        return round(1e6 / self.rate_hz)
