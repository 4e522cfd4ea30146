"""What the geofence breach check costs the plant each control period, in-process: no fence (the check returns at
once: every existing flight), the distance limits alone, and the largest fence PX4's dataman holds (one polygon of
64 vertices) with both limits. The plant's period is 4000 us; its own CPU cost per period is ~126 us
(docs/plant.md, "Measured").

    .venv/bin/python benchmarks/bench_geofence.py [--checks 20000]
"""

from __future__ import annotations

import argparse
import math
import time
from types import SimpleNamespace

import numpy as np

from quadrotor.geodetic import Home
from sitl_plant.geofence import POLYGON_INCLUSION, Area
from sitl_plant.geofence_monitor import GeofenceMonitor
from sitl_plant.params import Params


def _monitor(limits: bool, vertices: int) -> GeofenceMonitor:
    p = Params()
    if limits:
        p.set("GF_MAX_HOR_DIST", 500.0)
        p.set("GF_MAX_VER_DIST", 120.0)
    state = np.zeros(12)
    state[6], state[8], state[10] = 3.0, 4.0, 2.0  # inside everything: the whole check runs every time
    vehicle = SimpleNamespace(estimate=lambda: state, crashed=False, t_us=0)
    host = SimpleNamespace(params=p, home=Home(), home_enu=np.zeros(3), vehicle=vehicle, epoch=1)
    m = GeofenceMonitor(host, SimpleNamespace())  # type: ignore[arg-type]
    if vertices:
        ring = [(100.0 * math.cos(2 * math.pi * k / vertices), 100.0 * math.sin(2 * math.pi * k / vertices))
                for k in range(vertices)]
        m.areas = [Area(POLYGON_INCLUSION, 0, np.array(ring))]
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checks", type=int, default=20000)
    n = ap.parse_args().checks
    for name, limits, vertices in (("no fence", False, 0), ("GF_MAX_HOR_DIST + GF_MAX_VER_DIST", True, 0),
                                   ("both limits + a 64-vertex polygon", True, 64)):
        m = _monitor(limits, vertices)
        m.check()
        t0 = time.perf_counter()
        for _ in range(n):
            m.check()
        us = (time.perf_counter() - t0) / n * 1e6
        assert not m.breached
        print(f"{name:36s} {us:7.2f} us per control period ({us / 4000 * 100:.2f} % of a 250 Hz period)")


if __name__ == "__main__":
    main()
