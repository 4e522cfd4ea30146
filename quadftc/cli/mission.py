"""``quadftc mission upload|download|clear``: mission files to and from a vehicle over MAVLink."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from quadftc.ground.mission_client import MissionClient, MissionProtocolError
from quadftc.ground.mission_files import format_of, load_mission, same_items, save_mission
from quadrotor.geodetic import Home

DEFAULT_CONNECT = "udpin:0.0.0.0:14550"
DEFAULT_TIMEOUT_S = 5.0
DEFAULT_HOME = f"{Home().lat_deg},{Home().lon_deg},{Home().alt_m:g}"

DESCRIPTION = (
    "Upload a mission file (.plan from QGroundControl, .waypoints in QGC WPL 110 as MAVProxy writes) to a "
    "vehicle, download the vehicle's mission into one, or clear it. Speaks the MAVLink mission protocol with "
    "the devguide's timeouts and retries (1.5 s, 0.25 s per item, 5 retries). A file is checked before anything "
    "is sent. URL is a pymavlink connection string: the default listens where a PX4 SITL (and sitl_plant) "
    "sends to its ground station; use udpout:HOST:PORT to reach a vehicle that listens. "
    "Exit status: 0 done, 2 failed (with the reason on one line)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="mission_action", metavar="ACTION", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--connect", metavar="URL", default=DEFAULT_CONNECT,
                       help="pymavlink connection string of the vehicle's link (default: %(default)s)")
        p.add_argument("--timeout", metavar="S", type=float, default=DEFAULT_TIMEOUT_S,
                       help="how long to wait for the vehicle's HEARTBEAT before giving up (default: %(default)s)")
        p.add_argument("--target-system", metavar="ID", type=int, default=None,
                       help="talk to this system id only (default: the first autopilot heard)")

    fmt = argparse.HelpFormatter
    up = actions.add_parser("upload", help="send FILE to the vehicle", formatter_class=fmt,
                            description="Check FILE, then upload it (MISSION_COUNT, MISSION_REQUEST_INT, "
                            "MISSION_ITEM_INT, MISSION_ACK).")
    up.add_argument("file", metavar="FILE", type=Path, help="mission file: .plan or .waypoints")
    up.add_argument("--verify", action="store_true",
                    help="after the upload, download the mission again and compare it with FILE, item by item")
    common(up)
    down = actions.add_parser("download", help="write the vehicle's mission to FILE", formatter_class=fmt,
                              description="Download the vehicle's mission and write it to FILE (.plan or "
                              ".waypoints, by suffix). The file loads back to the items the vehicle sent.")
    down.add_argument("file", metavar="FILE", type=Path, help="file to write: .plan or .waypoints")
    down.add_argument("--home", metavar="LAT,LON,ALT", default=DEFAULT_HOME,
                      help="planned home written into a .plan (degrees, degrees, metres AMSL; default: PX4 SITL's "
                      "home %(default)s); the items do not depend on it")
    common(down)
    clear = actions.add_parser("clear", help="delete the vehicle's mission", formatter_class=fmt,
                               description="Clear the vehicle's mission (MISSION_CLEAR_ALL, MISSION_ACK).")
    common(clear)


def run(args: argparse.Namespace) -> int:
    action = args.mission_action
    handlers = {"upload": _upload, "download": _download, "clear": _clear}
    try:
        return handlers[action](args)
    except (ValueError, MissionProtocolError, OSError) as exc:  # MissionFileError is a ValueError
        return _fail(action, str(exc))


def _fail(action: str, reason: str) -> int:
    print(f"quadftc mission {action}: error: {reason}", file=sys.stderr)
    return 2


def _client(args: argparse.Namespace):
    if not args.timeout > 0:
        raise ValueError(f"--timeout {args.timeout} must be > 0 s")
    return MissionClient(args.connect, heartbeat_timeout_s=args.timeout, target_system=args.target_system)


def _upload(args: argparse.Namespace) -> int:
    mission = load_mission(args.file)  # every check happens here, before the link is opened
    with _client(args) as client:
        client.upload(mission.items)
        where = f"system {client.target_system} on {args.connect}"
        if args.verify:
            back = client.download().items
            if not same_items(back, mission.items):
                first = next((i for i, (a, b) in enumerate(zip(back, mission.items, strict=False))
                              if not same_items([a], [b])), min(len(back), len(mission.items)))
                return _fail("upload", f"verify: the vehicle's mission differs from {args.file} at item {first} "
                             f"({len(back)} items on the vehicle, {len(mission.items)} in the file)")
    verified = ", verified" if args.verify else ""
    print(f"uploaded {len(mission.items)} items from {args.file} to {where}{verified}")
    return 0


def _download(args: argparse.Namespace) -> int:
    format_of(args.file)  # a bad suffix fails before the link is opened
    home = Home.parse(args.home)
    if not args.file.parent.is_dir():
        raise ValueError(f"{args.file}: directory {args.file.parent} does not exist")
    with _client(args) as client:
        result = client.download()
        where = f"system {client.target_system} on {args.connect}"
    if not result.items:
        return _fail("download", f"{where} has no mission (MISSION_COUNT 0); {args.file} not written")
    save_mission(args.file, result.items, home=home)
    print(f"downloaded {len(result.items)} items from {where} to {args.file}")
    return 0


def _clear(args: argparse.Namespace) -> int:
    with _client(args) as client:
        client.clear()
        where = f"system {client.target_system} on {args.connect}"
    print(f"cleared the mission of {where}")
    return 0
