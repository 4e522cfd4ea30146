"""Real-time soak (issue 26, item 5): the square flown in a loop at real-time pace for ``--minutes`` of wall time,
with the companion's telemetry going to a Mosquitto this script starts, signed MQTT commands coming in, and a
pymavlink ground station attached; then the same for ``--baseline-seconds`` (60) in the same invocation, the baseline.

    .venv/bin/python benchmarks/bench_soak_realtime.py --minutes 60 [--baseline-seconds 60] [--command-every 2]
        [--realtime]

Each run starts its own broker, ``sitl_plant`` (PX4_SIM_SPEED_FACTOR=1: lockstep at real-time pace, as PX4 SITL
runs by default: mission time runs at most as fast as the wall clock and waits for a late answer; with
``--realtime`` the plant's wall-clock mode instead, which steps on and flies the last command) and ``companion``
(CISMC, ``--command-key``: every command signed). The mission is the square of tests/companion/companion_stack.py
repeated lap after lap (40 s a lap) for the run's length. While it flies, the
script reads the ground station's stream, samples the resident memory (VmRSS) of both daemons every
``--rss-every`` seconds, and every ``--command-every`` seconds publishes a signed ``clear_fault`` and times it
to the companion's ``fault_cleared`` event. At the end it prints, for each run:

- RSS growth of each daemon in MB per hour: the least-squares slope of VmRSS over time, from the first 20 % of the
  run (at least 30 s: imports, JIT and allocator warm-up) on;
- missed control deadlines: the companion's answers sent later than one period after their state came (its
  --stats), and with ``--realtime`` the plant's periods stepped before their answer had come; in lockstep a late
  answer delays mission time instead, so the pace (mission seconds per wall second) is printed too;
- state -> command latency p50/p99 at the vehicle (the plant's histogram) and MQTT command -> confirmation
  latency p50/p99 (this script's clock);
- record completeness: the rows of the plant's and the companion's full-rate records against the periods flown,
  and gaps in their time columns; MQTT telemetry messages received against the configured rate.

and the goals: RSS growth <= 2 MB/h for both daemons, the soak's latency p99 within 2x of the baseline's. Exit 1 if
a daemon died, a record has a gap or a command went unconfirmed (the goals are printed, not enforced: they are the
machine's as much as the code's).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import secrets
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ["MAVLINK20"] = "1"
REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests"), str(REPO / "tests" / "companion")]

import numpy as np  # noqa: E402
from companion_stack import SQUARE_POINTS, Processes, Subscriber, free_tcp_port, start_flight  # noqa: E402

from mavframe.command_signature import signed_command  # noqa: E402
from quadrotor.geodetic import Home  # noqa: E402
from quadrotor.mission import MissionItem, items_from_points  # noqa: E402

LAP_S = 40.0  # the square's last point is at 40 s, back over the first corner's start
PERIOD_US = 4000
TELEMETRY_HZ = 20.0  # the companion's default --telemetry-rate
RSS_GOAL_MB_H = 2.0
P99_GOAL_RATIO = 2.0


def looped_square(seconds: float) -> list[MissionItem]:
    """The square's points lap after lap (each lap's times 40 s later) until ``seconds`` are covered."""
    laps = max(1, math.ceil(seconds / LAP_S))
    lap_points = SQUARE_POINTS[1:]
    points = [SQUARE_POINTS[0]] + [(t + lap * LAP_S, x, y, z) for lap in range(laps) for t, x, y, z in lap_points]
    return items_from_points(points, Home())


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


def growth_mb_per_h(samples: list[tuple[float, int]], skip_s: float) -> float:
    """Least-squares slope of VmRSS (KiB) over time (s) from ``skip_s`` on, in MB (10^6 bytes) per hour."""
    pts = [(t, k) for t, k in samples if t >= skip_s and k > 0]
    if len(pts) < 2:
        return math.nan
    t, k = np.array(pts, dtype=float).T
    slope_kib_s = np.polyfit(t, k, 1)[0]
    return float(slope_kib_s * 1024 * 3600 / 1e6)


def record_times(path: Path) -> np.ndarray:
    """The t_us column of a full-rate record (the plant's or the companion's: both have it first)."""
    with path.open() as f:
        next(f)  # header
        return np.array([int(float(line.split(",", 1)[0])) for line in f if line.strip()], dtype=np.int64)


def completeness(times: np.ndarray) -> tuple[int, int, int]:
    """(rows, periods from the first row's time to the last's, gaps: steps other than one period)."""
    if len(times) == 0:
        return 0, 0, 0
    steps = np.diff(times)
    return len(times), int((times[-1] - times[0]) // PERIOD_US) + 1, int((steps != PERIOD_US).sum())


def pct(v: list[float], q: float) -> float:
    return float(np.percentile(v, q)) if v else math.nan


@dataclass
class Run:
    label: str
    seconds: float
    rss: dict[str, list[tuple[float, int]]] = field(default_factory=dict)
    plant_loop: dict = field(default_factory=dict)
    companion_loop: dict = field(default_factory=dict)
    command_latency_s: list[float] = field(default_factory=list)
    commands_sent: int = 0
    telemetry: int = 0
    wall_s: float = 0.0
    mission_s: float = 0.0
    plant_rec: tuple[int, int, int] = (0, 0, 0)
    companion_rec: tuple[int, int, int] = (0, 0, 0)
    alive: bool = False
    problems: list[str] = field(default_factory=list)

    def growth(self, name: str) -> float:
        return growth_mb_per_h(self.rss[name], max(30.0, 0.2 * self.wall_s))


def fly(label: str, seconds: float, tmp: Path, a: argparse.Namespace) -> Run:
    run = Run(label, seconds)
    d = tmp / label
    d.mkdir()
    procs = Processes(d)
    key = secrets.token_bytes(32)
    port = free_tcp_port()
    procs.mosquitto(port)
    sub = Subscriber(port)
    topic = "quadftc/1/cmd"
    plant_stats = d / "plant-stats.json"
    f = None
    try:
        plant_args = ("--stats", str(plant_stats), *(("--realtime",) if a.realtime else ()))
        f = start_flight(procs, looped_square(seconds), plant_args=plant_args,
                         companion_args=("--mqtt", f"mqtt://127.0.0.1:{port}", "--mqtt-allow-anonymous-commands",
                                         "--command-key", key.hex()))
        pids = {"plant": f.plant.popen.pid, "companion": f.companion.popen.pid}
        run.rss = {k: [] for k in pids}
        f.start_mission()
        t0 = time.monotonic()
        telemetry_from = len(sub.of("/telemetry"))
        next_rss, next_cmd, sent_at = t0, t0 + a.command_every, {}
        # the run's length is wall time (a loaded machine slows a lockstep mission down; the cost stays bounded)
        while (now := time.monotonic()) - t0 < seconds:
            if not (f.plant.alive() and f.companion.alive()):
                run.problems.append("a daemon exited during the flight")
                break
            if now >= next_rss:
                for k, pid in pids.items():
                    run.rss[k].append((now - t0, rss_kib(pid)))
                next_rss += a.rss_every
            if now >= next_cmd:
                ident = f"soak-{run.commands_sent}"
                sent_at[ident] = time.monotonic()
                sub.publish(topic, signed_command(key, topic, {"cmd": "clear_fault", "id": ident},
                                                  time.time_ns() // 1000, "soak"))
                run.commands_sent += 1
                next_cmd += a.command_every
            f.gcs.recv(None, 0.05)
        run.wall_s = time.monotonic() - t0
        run.mission_s = f.gcs.last_time_ms / 1000
        for k, pid in pids.items():
            run.rss[k].append((run.wall_s, rss_kib(pid)))
        run.telemetry = len(sub.of("/telemetry")) - telemetry_from
        # the last commands' confirmations, bounded
        end = time.monotonic() + 10.0
        while time.monotonic() < end and len(sub.events("fault_cleared")) < run.commands_sent:
            time.sleep(0.05)
        arrived = {e["id"]: t for t, e in sub.of("/events") if e.get("event") == "fault_cleared"}
        run.command_latency_s = [arrived[i] - s for i, s in sent_at.items() if i in arrived]
        if len(run.command_latency_s) < run.commands_sent:
            run.problems.append(f"{run.commands_sent - len(run.command_latency_s)} of {run.commands_sent} signed "
                                "commands not confirmed")
        run.alive = f.plant.alive() and f.companion.alive()
        f.finish()
        run.plant_loop = json.loads(plant_stats.read_text())["loop"]
        if f.stats_path.exists():
            run.companion_loop = json.loads(f.stats_path.read_text())["loop"]
        run.plant_rec = completeness(record_times(f.plant_record))
        run.companion_rec = completeness(record_times(f.companion_record))
        for name, (rows, periods, gaps) in (("plant", run.plant_rec), ("companion", run.companion_rec)):
            if gaps or rows != periods:
                run.problems.append(f"the {name}'s record: {rows} rows for {periods} periods, {gaps} gaps")
        for p in procs.procs:
            if "Traceback" in p.log():
                run.problems.append(f"{p.name}: a traceback in its log")
    finally:
        if f is not None:
            f.gcs.close()
        sub.close()
        procs.close()
    return run


def report(r: Run) -> None:
    lp = r.plant_loop
    print(f"{r.label}: {r.wall_s:.1f} s of wall time, {r.mission_s:.1f} s of mission flown (pace "
          f"{r.mission_s / max(r.wall_s, 1e-9):.3f}); both daemons up at the end: {r.alive}")
    for k in ("plant", "companion"):
        s = r.rss[k]
        print(f"  {k:9s} VmRSS {s[0][1] / 1024:.1f} -> {s[-1][1] / 1024:.1f} MiB ({len(s)} samples); growth "
              f"{r.growth(k):+.2f} MB/h (slope from {max(30.0, 0.2 * r.wall_s):.0f} s on)")
    print(f"  missed deadlines: companion {r.companion_loop.get('missed_deadlines')} of "
          f"{r.companion_loop.get('states_answered')} answers later than a period; plant (--realtime only) "
          f"{lp.get('missed_deadlines')} of {lp.get('answered')}, periods > 1 period late {lp.get('late_steps')}")
    print(f"  state -> command latency at the vehicle  p50 {lp.get('latency_p50_us')} us  p99 "
          f"{lp.get('latency_p99_us')} us  max {lp.get('latency_max_us')} us")
    lat = [v * 1e3 for v in r.command_latency_s]
    print(f"  MQTT signed command -> confirmation  p50 {pct(lat, 50):.1f} ms  p99 {pct(lat, 99):.1f} ms  max "
          f"{max(lat, default=math.nan):.1f} ms ({len(lat)} of {r.commands_sent} confirmed)")
    (pr, pp, pg), (cr, cp, cg) = r.plant_rec, r.companion_rec
    expected_tel = TELEMETRY_HZ * r.wall_s
    print(f"  records: plant {pr} rows of {pp} periods ({100.0 * pr / max(pp, 1):.3f} %, {pg} gaps), companion "
          f"{cr} of {cp} ({100.0 * cr / max(cp, 1):.3f} %, {cg} gaps); MQTT telemetry {r.telemetry} messages of "
          f"~{expected_tel:.0f} at {TELEMETRY_HZ:g} Hz ({100.0 * r.telemetry / max(expected_tel, 1):.1f} %)")
    for p in r.problems:
        print(f"  PROBLEM: {p}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0, help="length of the soak, wall-clock minutes [60]")
    ap.add_argument("--baseline-seconds", type=float, default=60.0, help="length of the baseline run [60]")
    ap.add_argument("--command-every", type=float, default=2.0, metavar="S", help="a signed command every S s [2]")
    ap.add_argument("--realtime", action="store_true",
                    help="the plant's wall-clock mode (--realtime) instead of lockstep at real-time pace")
    ap.add_argument("--rss-every", type=float, default=5.0, metavar="S", help="VmRSS sampled every S s [5]")
    a = ap.parse_args(argv)
    os.environ["PX4_SIM_SPEED_FACTOR"] = "1"  # the plants this starts: lockstep at real-time pace
    if not 0 < a.minutes * 60 <= 249 * LAP_S or not 0 < a.baseline_seconds <= 249 * LAP_S:
        ap.error(f"--minutes and --baseline-seconds: > 0 and at most {249 * LAP_S / 60:g} minutes (1000 mission "
                 "items)")
    with tempfile.TemporaryDirectory(prefix="quadftc-soak-rt-") as d:
        print(f"baseline: {a.baseline_seconds:g} s in real time ...", flush=True)
        base = fly("baseline", a.baseline_seconds, Path(d), a)
        report(base)
        print(f"soak: {a.minutes:g} min in real time ...", flush=True)
        soak = fly("soak", a.minutes * 60.0, Path(d), a)
        report(soak)
    print("goals:")
    for k in ("plant", "companion"):
        g = soak.growth(k)
        print(f"  {k} RSS growth {g:+.2f} MB/h <= {RSS_GOAL_MB_H:g}: {'met' if g <= RSS_GOAL_MB_H else 'NOT met'}")
    for what, s, b in (("state -> command", soak.plant_loop.get("latency_p99_us"),
                        base.plant_loop.get("latency_p99_us")),
                       ("MQTT command", pct(soak.command_latency_s, 99), pct(base.command_latency_s, 99))):
        if s is None or b is None or not (b > 0):
            print(f"  {what} p99: not measured")
            continue
        ratio = s / b
        print(f"  {what} p99 soak/baseline {ratio:.2f} <= {P99_GOAL_RATIO:g}: "
              f"{'met' if ratio <= P99_GOAL_RATIO else 'NOT met'}")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    ok = not base.problems and not soak.problems
    print("OK" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
