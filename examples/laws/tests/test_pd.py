"""The pd example law: registered by this package's entry point, flown in-process, swept, and through the stack."""

import json
import re
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

from quadftc.lab.batch import run_batch
from quadftc.lab.flight_data import FlightData
from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import fly, simulate
from quadlaws.controller import ControllerConfig
from quadlaws.gains import GainsError
from quadlaws.law import LawContext
from quadlaws.registry import get_law
from quadrotor.airframe import load_airframe
from quadrotor.fault import Fault


def quadftc(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "quadftc", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


def test_pd_is_registered_by_this_package():
    ep = next(ep for ep in entry_points(group="quadftc.laws") if ep.name == "pd")
    assert ep.value == "quadftc_example_laws.pd:LAW" and ep.dist.metadata["Name"] == "quadftc-example-laws"
    law = get_law("pd")
    assert law.compiled and law.output == "u" and law.n_state == 0


def test_pd_tracks_the_square():
    # Each loop is critically damped at w (kp = w^2, kd = 2w): a ramp reference of 0.15-0.25 m/s with feed-forward
    # of its acceleration leaves errors only at the corners' velocity steps dv ~ 0.25 m/s, settling in ~2/w = 1.4 s
    # (peak error ~ dv / (e w) ~ 0.07 m).
    s = simulate(Scenario(controller=ControllerConfig(law="pd"))).summary
    assert s["completed"] and s["max_position_error_m"] < 0.12 and s["rms_position_error_m"] < 0.04
    assert s["settings"]["law"] == {"name": "pd", "source": get_law("pd").source, "kind": "compiled",
                                    "output": "u", "state_size": 0}
    assert s["settings"]["gains"]["kp_att"] == 100.0  # the gains, whole, from pd.yaml


def test_pd_gains_are_checked_by_key_value_and_range(tmp_path):
    ctx = LawContext(load_airframe("paper"), ControllerConfig(law="pd"), 0.004)
    bad = tmp_path / "pd.yaml"
    bad.write_text("kp_att: -1\n")
    with pytest.raises(GainsError, match=re.escape(f"{bad}: kp_att = -1.0 is out of range; allowed [0, 100000]")):
        get_law("pd").read_gains(str(bad), ctx)


def test_the_batch_sweep_of_pd_is_the_single_flights_verdict():
    sc = Scenario(controller=ControllerConfig(law="pd"), fault=Fault.hard_over(1, 0.0, 4.0), duration_s=8.0)
    gammas = np.array([0.3, 0.6])
    acc = run_batch(sc, gammas)
    for g, row in zip(gammas, acc, strict=True):
        assert np.array_equal(row, fly(sc.with_gamma(float(g)), record=False).acc, equal_nan=True)


@pytest.mark.processes
def test_pd_flies_through_the_stack_as_simulate_flies_it(tmp_path):
    """quadftc fly starts sitl_plant and a companion that loads pd from the registry; lockstep = simulate."""
    argv = ["--controller", "pd", "--duration", "6", "--gamma", "0.3", "--fault-time", "3"]
    r = quadftc("fly", *argv, "--out", str(tmp_path / "fly"), "--no-plots", "--no-progress", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "fly" / "summary.json").read_text())
    ref = fly(Scenario(controller=ControllerConfig(law="pd"), fault=Fault.hard_over(1, 0.3, 3.0), duration_s=6.0))
    data = FlightData.load_csv(tmp_path / "fly" / "flight.csv")
    assert summary["path"] == "stack" and summary["controller"] == "pd"
    a, b = ref.data.table(), data.table()
    assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
