"""No stock command crashes a healthy vehicle (issue 21): a seeded random walk over the commands a ground station
sends (takeoff, a goto up to 500 m away, hold, RTL, land, a PX4 mission with speed changes), each interrupting the
last at a random moment of vehicle time, flown through the real plant and companion (lockstep, as fast as they go).
Every sequence ends with an RTL and waits for the landing and the disarm; it prints the crashes, the sequences that
did not end landed, and the time taken.

    python benchmarks/bench_stock_flows.py --sequences 200 --seed 1      # the benchmark (hours on two cores)
    python benchmarks/bench_stock_flows.py --sequences 3                 # a quick look

tests/gcs/test_stock_flows.py runs a few sequences in CI and requires zero crashes.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests" / "gcs")]

from gcs_stack import Stack, start_stack  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from quadrotor.geodetic import Home, enu_to_geodetic  # noqa: E402

M = mavutil.mavlink
ACTIONS = ("goto", "hold", "rtl", "land", "mission", "takeoff")
MAX_GOTO_M = 500.0
SEQUENCE_VEHICLE_S = 900.0  # a sequence (its RTL included) ends within this much vehicle time
SEQUENCE_WALL_S = 900.0


@dataclass
class Tally:
    sequences: int = 0
    crashes: list[str] = field(default_factory=list)
    not_landed: list[str] = field(default_factory=list)
    commands: int = 0


class Ground:
    """A pymavlink ground station on the plant's ground link; every wait bounded in wall and vehicle time."""

    def __init__(self, stack: Stack) -> None:
        self.conn = mavutil.mavlink_connection(stack.mavsdk_url.replace("udpin://", "udpin:"), source_system=255)
        self.t_ms = 0
        self.armed = False
        self.texts: list[str] = []
        self.conn.wait_heartbeat(timeout=60)

    def pump(self, wall_s: float) -> None:
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            t = m.get_type()
            if t == "GLOBAL_POSITION_INT":
                self.t_ms = m.time_boot_ms
            elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            elif t == "STATUSTEXT":
                self.texts.append(m.text)

    def command(self, cmd: int, *p: float) -> None:
        q = [*p, *([0.0] * (7 - len(p)))]
        self.conn.mav.command_long_send(1, 1, cmd, 0, *q)
        self.pump(0.05)

    def wait_vehicle(self, seconds: float, until_disarmed: bool = False) -> None:
        start = self.t_ms
        end = time.monotonic() + SEQUENCE_WALL_S
        while self.t_ms - start < seconds * 1000 and time.monotonic() < end:
            self.pump(0.05)
            if until_disarmed and not self.armed:
                return
            if any(t.startswith("crash:") for t in self.texts):
                return

    def upload(self, items: list[tuple[int, int, float, float, float, float, float]]) -> None:
        """(command, frame, param1, param2, east, north, up) rows as MISSION_ITEM_INT, answered as requested."""
        self.conn.mav.mission_count_send(1, 1, len(items), 0)
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            m = self.conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                                     timeout=0.5)
            if m is None:
                continue
            if m.get_type() == "MISSION_ACK":
                return
            cmd, frame, p1, p2, e, n, u = items[m.seq]
            lat, lon, _ = enu_to_geodetic(e, n, 0.0, Home())
            self.conn.mav.mission_item_int_send(1, 1, m.seq, frame, cmd, 0, 1, p1, p2, 0.0, math.nan,
                                                round(lat * 1e7), round(lon * 1e7), u, 0)


def px4_mission(rng: random.Random) -> list[tuple[int, int, float, float, float, float, float]]:
    out = []
    for _ in range(3):
        out.append((178, 2, 1.0, rng.uniform(1.0, 10.0), 0.0, 0.0, math.nan))
        out.append((16, 6, rng.choice((0.0, 1.0)), 0.0, rng.uniform(-80, 80), rng.uniform(-80, 80), rng.uniform(3, 30)))
    return out


def sequence(g: Ground, rng: random.Random, tally: Tally, steps: int) -> None:
    g.texts.clear()
    h = Home()
    g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    g.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
    for _ in range(steps):
        g.wait_vehicle(rng.uniform(0.2, 25.0))
        if any(t.startswith("crash:") for t in g.texts) or not g.armed:
            break
        what = rng.choice(ACTIONS)
        tally.commands += 1
        if what == "goto":
            r, a = rng.uniform(0.0, MAX_GOTO_M), rng.uniform(-math.pi, math.pi)
            lat, lon, _ = enu_to_geodetic(r * math.cos(a), r * math.sin(a), 0.0, h)
            g.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, rng.choice((math.nan, rng.uniform(-3, 3))), lat, lon,
                      h.alt_m + rng.uniform(2.0, 40.0))
        elif what == "hold":
            g.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)
        elif what == "rtl":
            g.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        elif what == "land":
            g.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan)
        elif what == "mission":
            g.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)
        else:
            g.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
    if g.armed and not any(t.startswith("crash:") for t in g.texts):
        g.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        g.wait_vehicle(SEQUENCE_VEHICLE_S, until_disarmed=True)
    tally.sequences += 1
    crash = next((t for t in g.texts if t.startswith("crash:")), None)
    if crash is not None:
        tally.crashes.append(f"sequence {tally.sequences}: {crash}")
    elif g.armed or not any(t.startswith("landed") for t in g.texts):
        tally.not_landed.append(f"sequence {tally.sequences}: {g.texts[-3:]}")


def run(sequences: int, seed: int, steps: int = 6, controller: str = "cismc") -> Tally:
    rng = random.Random(seed)
    tally = Tally()
    with tempfile.TemporaryDirectory() as tmp:
        stack = start_stack(Path(tmp), controller=controller)
        try:
            stack.wait_log("companion", "companion on", 120.0)
            g = Ground(stack)
            g.pump(1.0)
            g.upload(px4_mission(rng))
            for _ in range(sequences):
                sequence(g, rng, tally, steps)
                if tally.crashes:  # a crashed vehicle stays down until the plant restarts: a fresh stack
                    break
                g.wait_vehicle(0.0)
                g.pump(0.5)
        finally:
            stack.close()
    return tally


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sequences", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--steps", type=int, default=6, help="commands per sequence before the final RTL")
    ap.add_argument("--controller", default="cismc")
    a = ap.parse_args()
    t0 = time.monotonic()
    tally = run(a.sequences, a.seed, a.steps, a.controller)
    wall = time.monotonic() - t0
    print(f"{tally.sequences} sequences, {tally.commands} commands, seed {a.seed}, {a.controller}: "
          f"{len(tally.crashes)} crashes, {len(tally.not_landed)} not landed at the end, {wall:.0f} s wall")
    for line in tally.crashes + tally.not_landed:
        print("  " + line)
    sys.exit(1 if tally.crashes else 0)


if __name__ == "__main__":
    main()
