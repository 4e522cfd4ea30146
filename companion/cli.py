"""``companion``: the controller daemon (``python -m companion`` works too)."""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from typing import TYPE_CHECKING

from companion.config import CompanionConfig
from companion.daemon import Companion
from companion.link import LinkError
from companion.mqtt_bridge import MqttConfig
from mavframe import signing_key
from mavframe.connection import parse_url
from quadlaws.aftc import load_aftc_config
from quadlaws.controller import ControllerConfig
from quadlaws.gains import GainsError, load_pid_gains, pid_presets
from quadlaws.law import LawContext
from quadlaws.reference import REFERENCE_MODES
from quadlaws.registry import get_law, law_names
from quadrotor.airframe import AirframeError, preset_names
from quadrotor.cli_parser import ArgumentParser, naming_flag
from quadrotor.cli_paths import check_input_file, check_output_file
from quadrotor.geodetic import Home
from quadrotor.jit import announce_first_compile
from quadrotor.wire import STATE_SOURCES

if TYPE_CHECKING:
    from companion.config import CompanionConfig


# how CompanionConfig / ControllerConfig / MqttConfig word an error's subject -> the flag that sets it
CONFIG_FLAGS = {"control rate": "--rate", "target system": "--target-system", "state source": "--state-source",
                "link timeout": "--link-timeout", "telemetry rate": "--telemetry-rate", "poll time": "--poll",
                "filter bandwidth": "--filter-tau", "home": "--home", "MQTT": "--mqtt", "connection": "--connect",
                "reference": "--reference", "yaw": "--yaw-inversion", "PID preset": "--pid-preset",
                "control law": "--controller", "command window": "--command-window"}


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="companion",
        description="The companion computer: reads the vehicle's state over MAVLink, follows the mission the vehicle "
                    "holds, runs CISMC or PID through the paper's actuator filter and answers each state with motor "
                    "commands (HIL_ACTUATOR_CONTROLS, lockstep). Optional MQTT telemetry, events and commands.")
    p.add_argument("--connect", default="udpin:0.0.0.0:14540", metavar="URL",
                   help="vehicle link: udpin:HOST:PORT, udp:HOST:PORT or udpout:HOST:PORT [udpin:0.0.0.0:14540]")
    p.add_argument("--target-system", type=int, default=1, metavar="ID", help="the vehicle's system id [1]")
    p.add_argument("--target-component", type=int, default=1, metavar="ID",
                   help="the autopilot's component id [1]")
    p.add_argument("--signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing on the vehicle link: 64 hex digits, a passphrase (SHA-256, as MAVProxy) or "
                        "@FILE (a file holding either); the same key as the plant's --companion-signing-key. Frames "
                        "out are signed; unsigned or wrongly signed frames in are counted and ignored [off]")
    g = p.add_argument_group("control")
    g.add_argument("--controller", default="cismc", help=f"control law: {', '.join(law_names())} or "
                   "path/to/file.py:OBJECT [cismc]")
    g.add_argument("--gains", default=None, metavar="PATH",
                   help="gains YAML for the chosen law [the law's own, e.g. configs/controllers/<law>.yaml]")
    g.add_argument("--aftc-config", default=None, metavar="PATH",
                   help="law aftc's fault detection and reconfiguration parameters [configs/controllers/aftc.yaml]")
    g.add_argument("--pid-preset", default="per-degree",
                   help=f"reading of Table 4's PID gains: {', '.join(pid_presets())} [per-degree]")
    g.add_argument("--reference", default="ramp", help=f"how Table 3 moves between its points: "
                   f"{', '.join(REFERENCE_MODES)} [ramp]")
    g.add_argument("--yaw-inversion", default="desired", help="yaw used to invert Eq. (4): desired, measured "
                   "[desired]")
    g.add_argument("--filter-tau", type=float, default=50.0, metavar="1/S",
                   help="actuator saturation filter bandwidth [50]")
    g.add_argument("--airframe", default="paper",
                   help=f"the nominal model the controller knows: {', '.join(preset_names())} or a YAML path "
                        "[paper]")
    g.add_argument("--state-source", default="standard",
                   help=f"state messages to fly on: {', '.join(STATE_SOURCES)} (standard = ATTITUDE + "
                        "LOCAL_POSITION_NED, hil = HIL_STATE_QUATERNION) [standard]")
    g.add_argument("--rate", type=float, default=250.0, metavar="HZ",
                   help="control rate; must match the vehicle's state rate [250]")
    g.add_argument("--home", default=None, metavar="LAT,LON,ALT",
                   help="home for the mission's lat/lon, degrees and metres AMSL [47.397742,8.545594,488]")
    g.add_argument("--link-timeout", type=float, default=3.0, metavar="S",
                   help="no vehicle heartbeat for this long = vehicle lost [3]")
    g.add_argument("--poll", type=float, default=2.0, metavar="MS",
                   help="lockstep: after each answer, read the link without sleeping for up to this long while "
                        "the vehicle answers that fast (saves the ~40 us wake-up per datagram); 0 = never [2]")
    g = p.add_argument_group("MQTT (optional; the vehicle flies without a broker)")
    g.add_argument("--mqtt", default=None, metavar="URL", help="broker: mqtt://[user:pass@]host[:port] or mqtts://")
    g.add_argument("--mqtt-password-file", default=None, metavar="PATH",
                   help="the MQTT password: the first line of this file (with mqtt://USER@host), not in the URL")
    g.add_argument("--command-rate", type=float, default=10.0, metavar="N",
                   help="MQTT commands acted on per second at most, sustained (token bucket); more are refused "
                        "with an error event [10]")
    g.add_argument("--command-burst", type=float, default=20.0, metavar="N",
                   help="... and at most this many at once [20]")
    g.add_argument("--command-key", default=None, metavar="KEY",
                   help="MQTT commands must be signed with this key (HMAC-SHA256 with a timestamp, docs/companion.md "
                        "'Signed commands'): 64 hex digits, a passphrase or @FILE, as --signing-key; unsigned, badly "
                        "signed and replayed commands are refused and counted; without it every command is refused "
                        "unless --mqtt-allow-unsigned-commands [off]")
    g.add_argument("--command-window", type=float, default=30.0, metavar="S",
                   help="a signed command's timestamp must be within this many seconds of this computer's clock [30]")
    g.add_argument("--mqtt-allow-anonymous-commands", action="store_true",
                   help="obey commands although the broker session is anonymous (no user name): a lab bench only; "
                        "by default an anonymous companion publishes telemetry and events and refuses every command")
    g.add_argument("--mqtt-allow-unsigned-commands", action="store_true",
                   help="without --command-key, obey unsigned commands (then whoever the broker lets publish on the "
                        "command topic commands the vehicle): a lab bench only; by default a companion without "
                        "--command-key refuses every command")
    g.add_argument("--mqtt-ca", default=None, metavar="PATH", help="CA certificate file (turns TLS on)")
    g.add_argument("--mqtt-cert", default=None, metavar="PATH", help="client certificate (with --mqtt-key)")
    g.add_argument("--mqtt-key", default=None, metavar="PATH", help="client private key")
    g.add_argument("--mqtt-insecure", action="store_true", help="TLS without certificate/host name checks")
    g.add_argument("--mqtt-client-id", default=None, metavar="ID", help="MQTT client id [random]")
    g.add_argument("--telemetry-rate", type=float, default=20.0, metavar="HZ", help="telemetry rate, wall clock [20]")
    g = p.add_argument_group("output")
    g.add_argument("--record", default=None, metavar="PATH", help="write the full-rate controller record CSV")
    g.add_argument("--stats", default=None, metavar="PATH", help="write loop statistics JSON at exit")
    g.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"), help="[INFO]")
    return p


def config_from_args(a: argparse.Namespace) -> CompanionConfig:
    try:
        get_law(a.controller)
    except ValueError as exc:
        raise ValueError(f"--{exc}" if str(exc).startswith("controller ") else str(exc)) from None
    ctl = ControllerConfig(law=a.controller, pid_preset=a.pid_preset, reference=a.reference,
                           yaw_for_inversion=a.yaw_inversion, filter_tau=a.filter_tau, aftc=a.aftc_config,
                           gains=a.gains)
    parse_url(a.connect)  # a bad --connect is a usage error, not one found when the link opens
    for flag, path in (("--record", a.record), ("--stats", a.stats)):
        if path is not None:
            check_output_file(flag, path)
    for flag, path, what in (("--mqtt-ca", a.mqtt_ca, "CA certificate file (PEM)"),
                             ("--mqtt-cert", a.mqtt_cert, "client certificate file (PEM)"),
                             ("--mqtt-key", a.mqtt_key, "client private key file (PEM)")):
        if path is not None:
            check_input_file(flag, path, what)
    mqtt = None
    if a.mqtt:
        mqtt = MqttConfig.from_url(a.mqtt, password_file=a.mqtt_password_file, ca_file=a.mqtt_ca,
                                   cert_file=a.mqtt_cert, key_file=a.mqtt_key,
                                   tls_insecure=a.mqtt_insecure, client_id=a.mqtt_client_id)
    home = Home.parse(a.home) if a.home else Home()
    key = None
    if a.signing_key is not None:
        try:
            key = signing_key(a.signing_key)
        except ValueError as e:
            raise ValueError(f"--signing-key: {e}") from None
    command_key = None
    if a.command_key is not None:
        try:
            command_key = signing_key(a.command_key)
        except ValueError as e:
            raise ValueError(f"--command-key: {e}") from None
    return CompanionConfig(signing_key=key, command_key=command_key, command_window_s=a.command_window,
                           allow_anonymous_commands=a.mqtt_allow_anonymous_commands,
                           allow_unsigned_commands=a.mqtt_allow_unsigned_commands, connect=a.connect,
                           controller=ctl, airframe=a.airframe,
                           state_source=a.state_source,
                           target_system=a.target_system, target_component=a.target_component, home=home,
                           rate_hz=a.rate, record=a.record, stats_path=a.stats, mqtt=mqtt,
                           telemetry_rate_hz=a.telemetry_rate, link_timeout_s=a.link_timeout,
                           poll_s=a.poll / 1000.0, command_rate=a.command_rate, command_burst=a.command_burst)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s companion %(levelname)s %(message)s")

    try:
        cfg = config_from_args(args)
        companion = Companion(cfg)
        # validate gains and presets now, not at the first switch
        load_pid_gains(cfg.controller.pid_preset, cfg.controller.pid_gains)
        if cfg.controller.aftc:  # a switch to aftc in flight reads it: refuse a bad file now
            load_aftc_config(cfg.controller.aftc)
        cfg.controller.law_spec.read_gains(cfg.controller.gains, LawContext(companion.airframe, cfg.controller,
                                                                            1.0 / cfg.rate_hz))
    except (ValueError, GainsError, AirframeError) as exc:
        print(f"companion: {naming_flag(str(exc), CONFIG_FLAGS)}", file=sys.stderr)
        return 2
    announce_first_compile()
    try:
        asyncio.run(companion.run())
    except LinkError as exc:
        print(f"companion: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        pass
    return 0
