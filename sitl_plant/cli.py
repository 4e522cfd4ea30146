"""``sitl_plant``: the simulated quadrotor as a MAVLink autopilot over UDP (see docs/plant.md)."""

from __future__ import annotations

import argparse
import importlib.util
import logging
import math
import os
import sys

from quadrotor.airframe import AirframeError, load_airframe
from quadrotor.cli_parser import ArgumentParser
from quadrotor.cli_paths import check_output_dir, check_output_file
from quadrotor.fault import FAULT_KINDS, Fault, FaultError, fault_vector
from quadrotor.geodetic import Home
from quadrotor.jit import announce_first_compile
from quadrotor.physics import Timing
from quadrotor.world_flags import (
    add_world_arguments,
    extra_faults_from_args,
    mismatch_from_args,
    primary_fault,
    world_from_args,
)
from sitl_plant.autopilot import Autopilot
from sitl_plant.config import PlantConfig
from sitl_plant.links import LinkError, parse_url, signing_key
from sitl_plant.params import LOSS_ACTIONS


class UsageError(ValueError):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="sitl_plant",
        description="The simulated quadrotor (the paper's model, motor limits and hard-over fault) as a PX4-like "
                    "MAVLink 2 autopilot on UDP. Ground stations connect on --gcs (QGroundControl and MAVProxy "
                    "listen on udpin:0.0.0.0:14550); the companion (controller) on --companion. Mission time "
                    "starts at MAV_CMD_MISSION_START on an armed vehicle.")
    p.add_argument("--airframe", default="paper", help="preset (paper, consistent-d, physical) or YAML path "
                                                       "[paper]")
    g = p.add_argument_group("fault (initial values of SIM_FAULT_MOT / _GAMMA / _T / _KIND; PARAM_SET changes them)")
    g.add_argument("--fault-motor", type=int, default=0, metavar="N", help="faulty motor 1-4, 0 none [0]")
    g.add_argument("--gamma", type=float, default=None, metavar="G", help="fault severity in [0, 1] [0]")
    g.add_argument("--fault-time", type=float, default=10.0, metavar="T", help="onset, mission seconds >= 0 [10]")
    g.add_argument("--fault-kind", default="hard-over", choices=FAULT_KINDS[1:],
                   help="hard-over: cap w1^2 <= (1-gamma) w2max (the paper's); loss-of-effectiveness: w^2 * "
                        "(1-gamma); stuck, total-loss, intermittent: docs/world.md [hard-over]")
    add_world_arguments(p.add_argument_group(
        "world (docs/world.md; all off by default). --airframe is the vehicle's true airframe; the scales change it. "
        "SIM_WIND_SPD / _DIR / _TURB change the wind at run time"), plant_airframe=False)
    g = p.add_argument_group("links (pymavlink connection strings: udpout:HOST:PORT, udpin:HOST:PORT)")
    g.add_argument("--gcs", default="udpout:127.0.0.1:14550", help="ground station link [udpout:127.0.0.1:14550]")
    g.add_argument("--gcs-listen", default=None, metavar="URL",
                   help="an extra listening GCS port, e.g. udpin:0.0.0.0:18570; each peer answered at its source")
    g.add_argument("--companion", default="udpout:127.0.0.1:14540", help="companion link [udpout:127.0.0.1:14540]")
    g.add_argument("--sysid", type=int, default=1, help="MAVLink system id 1-255 [1]")
    g.add_argument("--forward", action=argparse.BooleanOptionalAction, default=True,
                   help="MAVLink routing between the links, as PX4's MAV_x_FORWARD: the ground sees the companion's "
                        "HEARTBEAT and STATUSTEXT, and messages addressed to a component heard on another link reach "
                        "it (HIL_ACTUATOR_CONTROLS excepted; docs/plant.md) [--forward]")
    g.add_argument("--signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing on every link: 64 hex digits, a passphrase (SHA-256, as MAVProxy) or "
                        "@FILE (a file holding either); unsigned and wrongly signed frames are then rejected and "
                        "counted")
    g.add_argument("--companion-signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing on the companion link only (as --signing-key; overrides it there): the "
                        "companion must sign its HIL_ACTUATOR_CONTROLS with this key (companion --signing-key)")
    g = p.add_argument_group("clock")
    m = g.add_mutually_exclusive_group()
    m.add_argument("--lockstep", dest="realtime", action="store_false", default=False,
                   help="step one control period per companion answer (default)")
    m.add_argument("--realtime", dest="realtime", action="store_true",
                   help="pace by the wall clock, hold the last command")
    g.add_argument("--state-rate", type=float, default=250.0, metavar="HZ", help="control rate, Hz [250]")
    g.add_argument("--physics-rate", type=float, default=1000.0, metavar="HZ",
                   help="RK4 rate, a whole multiple of the control rate, Hz [1000]")
    g.add_argument("--resend-timeout", type=float, default=50.0, metavar="MS",
                   help="lockstep: resend the state after this long without an answer, ms [50]")
    g.add_argument("--poll", type=float, default=2.0, metavar="MS",
                   help="lockstep: after sending a state, read the companion's socket without sleeping for up to "
                        "this long (saves the ~40 us wake-up per datagram); 0 = always sleep in select [2]")
    g.add_argument("--speed-factor", type=float, default=None, metavar="X",
                   help="lockstep pace, as PX4 SITL: mission time runs at most X times the wall clock (1: real-time "
                        "pace, still deterministic); 0: as fast as the companion answers (quadftc fly, the tests) "
                        "[$PX4_SIM_SPEED_FACTOR, "
                        "else 1]")
    g.add_argument("--spin", type=float, default=0.5, metavar="MS",
                   help="real time: wake this long before each period's slot and spin to it, so the period starts "
                        "on time (a timer wake-up alone is ~170 us late, sometimes ms); 0 = sleep to the slot [0.5]")
    g.add_argument("--loss-timeout", type=float, default=1.0, metavar="S",
                   help="initial COM_OF_LOSS_T: companion loss after this long without commands, s [1.0]")
    g.add_argument("--loss-action", default="land", choices=tuple(LOSS_ACTIONS),
                   help="initial COM_OBL_ACT on companion loss [land]")
    p.add_argument("--home", default=None, metavar="LAT,LON,ALT", help="home, degrees and metres AMSL "
                                                                       "[47.397742,8.545594,488 (PX4 SITL)]")
    p.add_argument("--tlog", default=None, metavar="PATH", help="write a .tlog of every packet in and out")
    p.add_argument("--record", default=None, metavar="PATH", help="write the full-rate truth record CSV")
    g = p.add_argument_group("flight log (ULog, as PX4's logger with SDLOG_MODE 0: from arming to disarming, one "
                             "file per flight; docs/records.md)")
    m = g.add_mutually_exclusive_group()
    m.add_argument("--log-dir", default="log", metavar="DIR",
                   help="the log directory: DIR/YYYY-MM-DD/HH_MM_SS.ulg per flight (UTC), as PX4 SITL's [log]")
    m.add_argument("--ulog", default=None, metavar="PATH", help="one ULog file instead, written anew at each arming")
    m.add_argument("--no-log", action="store_true", help="no ULog")
    g.add_argument("--mcap", default=None, metavar="PATH", help="also the ULog's samples as an MCAP for Foxglove, "
                   "written anew at each arming (needs the logs extra)")
    p.add_argument("--stats", default=None, metavar="PATH",
                   help="write loop statistics JSON at exit: state -> command latency p50/p99/max, missed deadlines "
                        "and late steps (real time), counters, link statistics")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"), help="[INFO]")
    return p


def config_from_args(a: argparse.Namespace) -> PlantConfig:
    if not 0 <= a.fault_motor <= 4:
        raise UsageError(f"--fault-motor {a.fault_motor} is out of range; allowed 1-4 (0 for no fault)")
    gamma = 0.0 if a.gamma is None else a.gamma
    if not (math.isfinite(gamma) and 0.0 <= gamma <= 1.0):
        raise UsageError(f"--gamma {a.gamma!r} is out of range; allowed [0, 1]")
    if a.gamma is not None and a.fault_motor == 0:
        raise UsageError("--gamma needs --fault-motor N (1-4)")
    if not (math.isfinite(a.fault_time) and a.fault_time >= 0.0):
        raise UsageError(f"--fault-time {a.fault_time!r} is out of range; allowed >= 0 s")
    if not 1 <= a.sysid <= 255:
        raise UsageError(f"--sysid {a.sysid} is out of range; allowed 1-255")
    if not (math.isfinite(a.resend_timeout) and 1.0 <= a.resend_timeout <= 10000.0):
        raise UsageError(f"--resend-timeout {a.resend_timeout!r} ms is out of range; allowed [1, 10000]")
    if not (math.isfinite(a.poll) and 0.0 <= a.poll <= 100.0):
        raise UsageError(f"--poll {a.poll!r} ms is out of range; allowed [0, 100]")
    try:
        Timing(a.state_rate, a.physics_rate)
    except (ValueError, OverflowError) as e:
        raise UsageError(f"--state-rate {a.state_rate!r} / --physics-rate {a.physics_rate!r}: {e}") from None
    if not (math.isfinite(a.spin) and 0.0 <= a.spin <= 0.5 * 1000.0 / a.state_rate):
        raise UsageError(f"--spin {a.spin!r} ms is out of range; allowed [0, half a period]")
    speed = a.speed_factor
    if speed is None:
        env = os.environ.get("PX4_SIM_SPEED_FACTOR", "").strip()
        try:
            speed = float(env) if env else 1.0
        except ValueError:
            raise UsageError(f"PX4_SIM_SPEED_FACTOR={env!r} is not a number; allowed 0 or [0.01, 1000]") from None
    if not (math.isfinite(speed) and (speed == 0.0 or 0.01 <= speed <= 1000.0)):
        raise UsageError(f"speed factor {speed!r} is out of range; allowed 0 (as fast as possible) or [0.01, 1000]")
    a.speed_factor = speed
    if not (math.isfinite(a.loss_timeout) and 0.05 <= a.loss_timeout <= 60.0):
        raise UsageError(f"--loss-timeout {a.loss_timeout!r} s is out of range; allowed [0.05, 60]")
    try:
        fault = Fault(kind="none", gamma=0.0, onset_s=a.fault_time) if a.fault_motor == 0 else \
            primary_fault(a.fault_kind, a.fault_motor, gamma, a.fault_time, a.fault_ramp, a.fault_level)
        world = world_from_args(a)
        mismatch = mismatch_from_args(a)
        extra_faults = extra_faults_from_args(a)
        fault_vector((fault, *extra_faults))
        timing = Timing(a.state_rate, a.physics_rate)
        world.vector(timing.period_us, timing.substeps, mismatch.plant(load_airframe(a.airframe)).w2_max)
        try:
            home = Home.parse(a.home) if a.home else Home()
        except ValueError as e:
            raise UsageError(f"--home: {e}") from None
        for flag, url in (("--gcs", a.gcs), ("--companion", a.companion), ("--gcs-listen", a.gcs_listen)):
            if url is not None:
                try:
                    parse_url(url)
                except LinkError as e:
                    raise UsageError(f"{flag}: {e}") from None
        key = ckey = None
        for flag, text in (("--signing-key", a.signing_key), ("--companion-signing-key", a.companion_signing_key)):
            if text is not None:
                try:
                    k = signing_key(text)
                except LinkError as e:
                    raise UsageError(f"{flag}: {e}") from None
                key, ckey = (k, ckey) if flag == "--signing-key" else (key, k)
        if a.mcap is not None and a.no_log:
            raise UsageError("--mcap: written from the ULog's samples; allowed with --log-dir or --ulog, not --no-log")
        if a.mcap is not None and not all(importlib.util.find_spec(m) for m in ("mcap", "foxglove_schemas_protobuf")):
            raise UsageError("--mcap needs mcap and foxglove-schemas-protobuf: pip install 'quadftc[logs]'")
        for flag, path in (("--tlog", a.tlog), ("--record", a.record), ("--stats", a.stats), ("--ulog", a.ulog),
                           ("--mcap", a.mcap)):
            if path is not None:
                check_output_file(flag, path)
        log_dir = None if a.no_log or a.ulog else a.log_dir
        if log_dir is not None:
            check_output_dir("--log-dir", log_dir)
    except UsageError:
        raise
    except (FaultError, AirframeError, LinkError, ValueError) as e:
        raise UsageError(str(e)) from None
    assert fault.kind in FAULT_KINDS
    return PlantConfig(airframe=a.airframe, fault=fault, extra_faults=extra_faults, world=world, mismatch=mismatch,
                       gcs=a.gcs, gcs_listen=a.gcs_listen, companion=a.companion,
                       sysid=a.sysid, home=home, realtime=a.realtime, physics_rate_hz=a.physics_rate,
                       state_rate_hz=a.state_rate, tlog=a.tlog, record=a.record, signing_key=key,
                       log_dir=log_dir, ulog=None if a.no_log else a.ulog, mcap=a.mcap,
                       companion_signing_key=ckey,
                       resend_timeout_s=a.resend_timeout / 1000.0, loss_timeout_s=a.loss_timeout,
                       loss_action=LOSS_ACTIONS[a.loss_action], poll_s=a.poll / 1000.0, spin_s=a.spin / 1000.0,
                       speed_factor=a.speed_factor, stats_path=a.stats, forward=a.forward)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
    except UsageError as e:
        print(f"sitl_plant: error: {e}", file=sys.stderr)
        return 2
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s",
                        stream=sys.stderr)
    announce_first_compile()
    try:
        ap = Autopilot(cfg)
    except (LinkError, OSError) as e:
        print(f"sitl_plant: error: {e}", file=sys.stderr)
        return 2
    ap.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
