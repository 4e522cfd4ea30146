"""The cost of the vehicle's ULog, measured side by side in one run, alternated so that the machine's load falls on
both alike (goal: at most 5 % of a lockstep flight's wall time):

1. ``quadftc fly`` lockstep flights (plant, companion, ground; the wall time from mission start to end that
   summary.json reports) with the vehicle's flight.ulg and with ``--no-ulog``;
2. the plant alone against an echo peer that costs almost nothing (benchmarks/bench_plant_lockstep.py), the worst
   case: there the logging is all on the critical path, where in a flight it overlaps the companion's computing;
3. the logger in-process: one FlightUlog sample per control period, the topics due at PX4's intervals.

    .venv/bin/python benchmarks/bench_ulog.py [--duration 20] [--periods 10000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_plant_lockstep import run_process  # noqa: E402
from mavframe.flight_ulog import FlightUlog, VehicleSample  # noqa: E402
from quadrotor.airframe import load_airframe  # noqa: E402
from quadrotor.geodetic import Home  # noqa: E402


def logger_in_process(periods: int = 25000) -> float:
    """Microseconds per control period of FlightUlog alone (due check, sampling what is due, packing)."""
    af = load_airframe("paper")
    s = VehicleSample()
    s.x_true[:] = [0.01, 0.0, -0.02, 0.0, 0.3, 0.0, 1.0, 0.1, 2.0, 0.1, 2.0, 0.0]
    s.w2[:] = af.hover_w2
    s.w2_cap[:] = af.w2_max
    ned = [0.01, 0.02, 1.2, 0.0, 0.0, 0.0, 2.0, 1.0, -2.0, 0.1, 0.1, 0.0]
    with tempfile.TemporaryDirectory() as d:
        u = FlightUlog(Path(d) / "b.ulg", 0, Home(), af.w2_max, {"sys_name": "bench"}, [])
        t0 = time.perf_counter()
        for k in range(periods):
            t = k * 4000
            if u.due(t):
                s.ned_est = ned
                u.write(t, s)
        u.close()
        return (time.perf_counter() - t0) / periods * 1e6


def fly_wall_s(duration: float, out: Path, ulog: bool) -> float:
    r = subprocess.run([sys.executable, "-m", "quadftc", "fly", "--duration", str(duration), "--no-plots",
                        "--no-progress", "--out", str(out), *([] if ulog else ["--no-ulog"])], cwd=REPO,
                       env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(f"quadftc fly failed: {r.stderr[-2000:]}")
    assert (out / "flight.ulg").exists() == ulog
    return float(json.loads((out / "summary.json").read_text())["wall_time_s"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="mission seconds of each quadftc fly")
    ap.add_argument("--periods", type=int, default=10000)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    print(f"FlightUlog in-process: {logger_in_process():.2f} us per 4 ms control period")
    flights: dict[str, list[float]] = {"without": [], "with": []}
    with tempfile.TemporaryDirectory() as d:
        for i in range(a.rounds):
            for which in (("without", "with") if i % 2 == 0 else ("with", "without")):
                flights[which].append(fly_wall_s(a.duration, Path(d) / f"{which}{i}", which == "with"))
    fw = {k: statistics.median(v) for k, v in flights.items()}
    for k in ("without", "with"):
        print(f"quadftc fly {a.duration:g} s lockstep {k:7s} ULog: wall {fw[k]:.2f} s (median of {a.rounds}: "
              f"{', '.join(f'{v:.2f}' for v in flights[k])})")
    print(f"ULog cost in a flight: wall {100 * (fw['with'] / fw['without'] - 1):+.1f} % (goal <= 5 %)")
    runs: dict[str, list[dict[str, float]]] = {"without": [], "with": []}
    with tempfile.TemporaryDirectory() as d:
        for i in range(a.rounds):
            order = ("without", "with") if i % 2 == 0 else ("with", "without")
            for which in order:
                extra = ("--no-log",) if which == "without" else ("--ulog", str(Path(d) / f"b{i}.ulg"))
                runs[which].append(run_process(a.periods, False, extra))
        size = max((p.stat().st_size for p in Path(d).glob("*.ulg")), default=0)
    wall = {k: statistics.median(r["wall_s"] for r in v) for k, v in runs.items()}
    cpu = {k: statistics.median(r["cpu_us_per_period"] for r in v) for k, v in runs.items()}
    for k in ("without", "with"):
        each = ", ".join(f"{r['wall_s']:.3f}" for r in runs[k])
        print(f"lockstep {k:7s} ULog: wall {wall[k]:.3f} s for {a.periods} periods (median of {a.rounds}: "
              f"{each}), plant CPU {cpu[k]:.0f} us/period")
    print(f"ULog cost: wall {100 * (wall['with'] / wall['without'] - 1):+.1f} %, plant CPU "
          f"{100 * (cpu['with'] / cpu['without'] - 1):+.1f} % (goal <= 5 %); {size / 1024:.0f} KiB for "
          f"{a.periods * 0.004:.0f} s of flight; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
