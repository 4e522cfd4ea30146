"""The indi example law: its fault-aware allocation past the hover bound, its ESC telemetry through the stack."""

import json
import subprocess
import sys

import numpy as np
import pytest

from quadftc.lab.flight_data import FlightData
from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import fly, simulate
from quadlaws.controller import ControllerConfig
from quadlaws.registry import get_law
from quadrotor.airframe import load_airframe
from quadrotor.fault import Fault


def scenario(gamma: float, duration: float = 20.0, onset: float = 10.0) -> Scenario:
    return Scenario(airframe="physical", controller=ControllerConfig(law="indi"),
                    fault=Fault.hard_over(1, gamma, onset), duration_s=duration)


def test_indi_is_a_compiled_w2_law_that_reads_the_escs():
    law = get_law("indi")
    assert law.compiled and law.output == "w2" and law.esc_period_us is not None
    assert law.source.startswith("quadftc-example-laws ")


def test_indi_flies_past_the_hover_bound_by_giving_yaw_up():
    # gamma 0.8 > the hover bound 0.5007 (Eq. 2): with motor 1 at most 0.2 w2max, hover needs w2 + w4 and w1 + w3
    # unbalanced in yaw, so only a spinning vehicle completes. indi learns the cap from the ESC rpm within a period.
    af = load_airframe("physical")
    s = simulate(scenario(0.8)).summary
    assert s["completed"], s["crash"]
    assert s["yaw_control_lost"] is not None  # it spins: yaw given up, as designed
    rep = s["indi"]
    assert rep["detected"]["motor"] == 1 and 10.0 <= rep["detected"]["time_s"] <= 10.012
    assert abs(rep["detected"]["gamma_estimate"] - 0.8) < 0.004
    # the cap it allocates within is the applied w^2 the ESC reports: 0.2 w2max up to the rpm step (2 w dw ~ 3)
    assert abs(rep["caps_w2"][0] - 0.2 * af.w2_max) < 3.0 and rep["caps_w2"][1:] == [af.w2_max] * 3
    cismc = simulate(Scenario(airframe="physical", fault=Fault.hard_over(1, 0.8, 10.0), duration_s=20.0)).summary
    assert not cismc["completed"]  # the passive law, yaw held, cannot


@pytest.mark.processes
def test_indi_through_the_stack_reads_the_plants_esc_telemetry_as_simulate_does(tmp_path):
    """The companion asks the plant for ESC_TELEMETRY_1_TO_4 at indi's period; the stack flight equals simulate."""
    argv = ["--controller", "indi", "--airframe", "physical", "--gamma", "0.8", "--fault-time", "3",
            "--duration", "6"]
    r = subprocess.run([sys.executable, "-m", "quadftc", "fly", *argv, "--out", str(tmp_path / "fly"),
                        "--no-plots", "--no-progress"], capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "fly" / "summary.json").read_text())
    ref = fly(scenario(0.8, duration=6.0, onset=3.0))
    assert summary["indi"]["detected"]["motor"] == 1
    a, b = ref.data.table(), FlightData.load_csv(tmp_path / "fly" / "flight.csv").table()
    assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
