"""``quadftc fly``: one scenario through the real stack (sitl_plant and companion as processes, quadftc as GCS)."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mavframe import signing_key
from quadftc.cli.export import convert
from quadftc.ground.flight_runner import EXIT_NOT_FLOWN, FlyOptions, fly
from quadftc.ground.gcs import STOP_SIGNAL, Interrupted
from quadftc.lab.scenario import ScenarioError, add_scenario_arguments, scenario_from_args
from quadftc.lab.verdict import verdict_line
from quadlaws.registry import display_name, label
from quadrotor.jit import announce_first_compile

DESCRIPTION = (
    "Fly one scenario through the real stack: start sitl_plant and companion on free loopback UDP ports "
    "(lockstep unless --realtime), act as the ground station (wait for the heartbeat, upload the mission, arm, "
    "MAV_CMD_MISSION_START), show progress on stderr, and end when the duration of mission time is reached "
    "(disarm), on a crash, or on a wall-clock timeout. Writes plant.tlog, plant.csv and companion.csv (the raw "
    "records), flight.csv (merged), summary.json (the same schema and verdict as quadftc simulate) and the plots "
    "to --out, and prints the verdict line. With --connect it flies a plant and companion that are already "
    "running. Exit code 0 completed, 1 crashed, 2 could not fly (the reason on one line)."
)


def add_fly_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("flight")
    m = g.add_mutually_exclusive_group()
    m.add_argument("--lockstep", dest="realtime", action="store_false", default=False,
                   help="the plant steps one period per companion answer: deterministic, as fast as it goes")
    m.add_argument("--realtime", dest="realtime", action="store_true",
                   help="the plant paces itself by the wall clock (a 60 s mission takes 60 s)")
    g.add_argument("--heartbeat-timeout", type=float, default=None, metavar="S",
                   help="give up when no vehicle heartbeat arrives within S seconds [10 with --connect; 60 for the "
                        "plant fly starts, whose first start may compile its kernels]")
    g.add_argument("--wall-timeout", type=float, default=None, metavar="S",
                   help="give up when the flight has taken S wall seconds [2 x duration + 60]")
    g.add_argument("--mqtt", default=None, metavar="URL",
                   help="the companion's MQTT broker, e.g. mqtt://127.0.0.1:1883 (telemetry on quadftc/1/...)")
    g.add_argument("--command-key", default=None, metavar="KEY",
                   help="the companion fly starts obeys only MQTT commands signed with this key (64 hex digits, a "
                        "passphrase or @FILE; sign with quadftc command --command-key) [off]")
    g.add_argument("--mqtt-allow-anonymous-commands", action="store_true",
                   help="the companion fly starts obeys MQTT commands although its broker session is anonymous (a "
                        "lab bench; by default it refuses them)")
    g.add_argument("--mqtt-allow-unsigned-commands", action="store_true",
                   help="the companion fly starts obeys unsigned MQTT commands (a lab bench; by default, without "
                        "--command-key, it refuses every command)")
    g.add_argument("--signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing on the link between the plant and the companion fly starts (64 hex "
                        "digits, a passphrase or @FILE): the plant's --companion-signing-key, the companion's "
                        "--signing-key [off]")
    g.add_argument("--no-progress", action="store_true", help="no progress on stderr")
    g.add_argument("--no-ulog", action="store_true",
                   help="the vehicle writes no flight.ulg (sitl_plant --no-log; benchmarks/bench_ulog.py)")
    g.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                   help="the daemons' log level (their logs go to OUT/logs/)")
    c = p.add_argument_group("an already-running vehicle")
    c.add_argument("--connect", default=None, metavar="URL",
                   help="fly the vehicle on this pymavlink URL instead of starting the plant and companion, e.g. "
                        "udpin:0.0.0.0:14550 (where sitl_plant and PX4 SITL send their GCS stream)")
    c.add_argument("--plant-record", type=Path, default=None, metavar="CSV",
                   help="with --connect: the --record file of that sitl_plant, for the exact verdict")
    c.add_argument("--companion-record", type=Path, default=None, metavar="CSV",
                   help="with --connect: the --record file of that companion")
    c.add_argument("--end-action", default=None, choices=("disarm", "land", "none"),
                   help="at the end: force-disarm (the motors stop and the vehicle falls; the plant flushes its "
                        "record), MAV_CMD_NAV_LAND (lands, then disarms), or nothing [disarm for the daemons fly "
                        "starts, so its records end as simulate's; land with --connect: a fall would leave a plant "
                        "started by hand crashed until it restarts, and never force-disarm a real vehicle in the air]")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    add_fly_arguments(p)
    p.add_argument("--out", default=None, help="flight directory (default flights/stack-<controller>-g<gamma>)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--mcap", action="store_true", help="also write flight.mcap for Foxglove (docs/records.md); the "
                                                       "vehicle's ULog is flight.ulg, always")


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """SIGINT and SIGTERM end the flight at its next wait (``quadftc.ground.gcs.Interrupted``), which then disarms and
    stops the children in its ``finally`` blocks. A second signal of either kind raises at once."""
    def _flag(signum: int, _frame: Any) -> None:
        if STOP_SIGNAL:
            raise KeyboardInterrupt
        STOP_SIGNAL.append(signum)

    STOP_SIGNAL.clear()
    try:
        old = {s: signal.signal(s, _flag) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        STOP_SIGNAL.clear()


def signal_exit(signum: int, what: str) -> int:
    name = "SIGTERM" if signum == signal.SIGTERM else "SIGINT"
    print(f"quadftc {what}: interrupted ({name}); the plant and companion were stopped", file=sys.stderr)
    return 128 + signum


def fly_options(args: argparse.Namespace, out: Path, label: str = "fly"):  # -> FlyOptions

    for name in ("heartbeat_timeout", "wall_timeout"):
        v = getattr(args, name)
        if v is not None and not v > 0:
            raise ScenarioError(f"--{name.replace('_', '-')} {v!r} must be > 0 s")
    if (args.plant_record or args.companion_record) and not args.connect:
        raise ScenarioError("--plant-record/--companion-record go with --connect (fly writes its own records)")
    if bool(args.plant_record) != bool(args.companion_record):
        raise ScenarioError("give both --plant-record and --companion-record, or neither")
    if args.signing_key is not None:
        if args.connect:
            raise ScenarioError("--signing-key signs the link between the plant and companion fly starts; with "
                                "--connect give it to those daemons (sitl_plant --companion-signing-key, companion "
                                "--signing-key)")

        try:
            signing_key(args.signing_key)
        except ValueError as e:
            raise ScenarioError(f"--signing-key: {e}") from None
    mqtt_flags: list[str] = []
    if args.command_key is not None or args.mqtt_allow_anonymous_commands or args.mqtt_allow_unsigned_commands:
        if args.connect or not args.mqtt:
            raise ScenarioError("--command-key, --mqtt-allow-anonymous-commands and --mqtt-allow-unsigned-commands go "
                                "to the companion fly starts with --mqtt (with --connect, give them to that companion)")
        if args.command_key is not None and args.mqtt_allow_unsigned_commands:
            raise ScenarioError("--command-key and --mqtt-allow-unsigned-commands contradict each other: with a "
                                "command key every command must be signed")
        if args.command_key is not None:
            try:
                signing_key(args.command_key)
            except ValueError as e:
                raise ScenarioError(f"--command-key: {e}") from None
            key = args.command_key  # a key file's path as the companion, which may run elsewhere, finds it
            key = f"@{Path(key.strip()[1:]).resolve()}" if key.strip().startswith("@") else key
            mqtt_flags.append(f"--command-key={key}")
        if args.mqtt_allow_anonymous_commands:
            mqtt_flags.append("--mqtt-allow-anonymous-commands")
        if args.mqtt_allow_unsigned_commands:
            mqtt_flags.append("--mqtt-allow-unsigned-commands")
    return FlyOptions(out=out, realtime=args.realtime, connect=args.connect, plant_record=args.plant_record,
                      companion_record=args.companion_record, heartbeat_timeout_s=args.heartbeat_timeout,
                      wall_timeout_s=args.wall_timeout, end_action=args.end_action, plots=not args.no_plots,
                      progress=not args.no_progress, mqtt=args.mqtt, log_level=args.log_level, label=label,
                      signing_key=args.signing_key, companion_mqtt_flags=tuple(mqtt_flags),
                      ulog=not args.no_ulog)


def run(args: argparse.Namespace) -> int:
    try:
        sc = scenario_from_args(args)
        out = Path(args.out) if args.out else Path("flights") / f"stack-{label(sc.controller.law)}-g{sc.fault.gamma:g}"
        opts = fly_options(args, out)
    except ScenarioError as exc:
        print(f"quadftc fly: {exc}", file=sys.stderr)
        return 2

    announce_first_compile()
    try:
        with stop_on_signals():
            outcome = fly(sc, opts)
    except Interrupted as exc:
        return signal_exit(exc.signum, "fly")
    if outcome.code == EXIT_NOT_FLOWN and outcome.summary is None:
        print(f"quadftc fly: could not fly: {outcome.reason}", file=sys.stderr)
        return outcome.code
    s = outcome.summary
    assert s is not None
    if args.mcap and outcome.data is not None:
        convert(out, outcome.data, s, {"mcap": out / "flight.mcap"})
    if args.json:
        print(json.dumps(s, indent=2))
    elif "rms_position_error_m" in s:
        print(verdict_line(s))
    else:
        print(f"{display_name(s['controller'])}: {'COMPLETED' if s['completed'] else 'NOT COMPLETED'} "
              f"({s['verdict_source']})")
    if s.get("differs_from_simulate"):
        print(f"note: {s['differs_from_simulate']}", file=sys.stderr if args.json else sys.stdout)
    if outcome.reason:
        print(f"quadftc fly: {outcome.reason}", file=sys.stderr)
    loop = s.get("plant_loop")
    if loop and loop.get("answered"):
        missed = (f", {loop['missed_deadlines']} missed deadlines, {loop['late_steps']} late steps"
                  if s.get("clock") == "real time" else "")
        print(f"loop ({s.get('clock')}): state -> command latency p50 {loop['latency_p50_us']:.0f} us, p99 "
              f"{loop['latency_p99_us']:.0f} us, max {loop['latency_max_us']:.0f} us{missed}",
              file=sys.stderr if args.json else sys.stdout)
    rtf = s.get("real_time_factor")
    speed = f", {rtf:.1f}x real time" if rtf else ""
    print(f"flight directory: {out}  ({s['wall_time_s']:.1f} s wall{speed})", file=sys.stderr if args.json
          else sys.stdout)
    return outcome.code
