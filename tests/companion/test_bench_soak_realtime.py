"""benchmarks/bench_soak_realtime.py: its figures' arithmetic against hand-derived values, and a short run of the
whole script through real processes and a real Mosquitto (the hour-long soak is the benchmark's, not CI's)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import numpy as np
import pytest
from companion_stack import REPO, SQUARE_POINTS, child_env

SCRIPT = REPO / "benchmarks" / "bench_soak_realtime.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_soak_realtime", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, mod)  # dataclasses look their module up there
    spec.loader.exec_module(sys.modules[spec.name])
    return sys.modules[spec.name]


def test_the_looped_square_repeats_the_square_every_40_s():
    from quadrotor.geodetic import Home
    from quadrotor.mission import items_from_points

    b = _bench()
    items = b.looped_square(100.0)  # three laps cover 100 s
    assert len(items) == 1 + 3 * 4
    lap_points = [SQUARE_POINTS[0]] + [(t + 40.0 * k, x, y, z) for k in range(3) for t, x, y, z in SQUARE_POINTS[1:]]
    assert items == items_from_points(lap_points, Home())
    assert lap_points[-1] == (120.0, 0, 0, 2)


def test_rss_growth_and_record_completeness_figures():
    b = _bench()
    # 1 KiB a second is 1024 * 3600 bytes an hour: 3.6864 MB/h; the samples before skip_s are not in the fit
    samples = [(0.0, 50_000)] + [(float(t), 100_000 + t) for t in range(30, 91, 5)]
    assert b.growth_mb_per_h(samples, 30.0) == pytest.approx(3.6864, rel=1e-9)
    assert np.isnan(b.growth_mb_per_h(samples[:2], 30.0))
    # rows, periods from first to last row, steps other than 4 ms
    assert b.completeness(np.arange(0, 40_000, 4000)) == (10, 10, 0)
    assert b.completeness(np.array([0, 4000, 12000, 16000])) == (4, 5, 1)


@pytest.mark.processes
@pytest.mark.broker
def test_a_short_soak_runs_end_to_end_and_prints_every_figure():
    r = subprocess.run([sys.executable, str(SCRIPT), "--minutes", "0.2", "--baseline-seconds", "5",
                        "--command-every", "1", "--rss-every", "1"], capture_output=True, text=True, timeout=400,
                       env=child_env(), cwd=REPO, check=False)
    out = r.stdout
    assert r.returncode == 0, out + r.stderr[-3000:]
    assert out.strip().splitlines()[-1] == "OK"
    for label in ("baseline", "soak"):
        assert f"\n{label}: " in out and "both daemons up at the end: True" in out
    assert out.count(", 0 gaps), companion") == 2 and out.count("%, 0 gaps); MQTT telemetry") == 2
    assert out.count("state -> command latency at the vehicle  p50") == 2
    confirmed = [ln for ln in out.splitlines() if "MQTT signed command -> confirmation" in ln]
    assert len(confirmed) == 2
    for ln in confirmed:  # every signed command obeyed and confirmed
        n, of = ln.rsplit("(", 1)[1].split(" confirmed")[0].split(" of ")
        assert int(n) == int(of) > 0, ln
    assert "plant RSS growth" in out and "companion RSS growth" in out and "PROBLEM" not in out
