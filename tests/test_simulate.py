"""Whole in-process flights: tracking, determinism, batch = single, the CLI."""

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quadftc.lab.batch import run_batch
from quadftc.lab.flight_data import FlightData
from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import judge, simulate
from quadftc.lab.verdict import verdict_fields
from quadlaws.controller import ControllerConfig
from quadrotor.fault import Fault

ROOT = Path(__file__).resolve().parents[1]


def test_no_fault_cismc_tracks_the_square():
    # With the ramp reading the reference velocity is 0.15-0.25 m/s and jumps at each corner. The x/y loops
    # (mu = 15 >> |s|: linear, with integral action) have zero steady error to a ramp and settle a velocity step
    # dv within ~0.6 s, so the error stays below dv * 0.6 s ~ 0.1 m at the corners and near zero in between.
    s = simulate(Scenario(controller=ControllerConfig(law="cismc"))).summary
    assert s["completed"] and s["crash"] is None
    assert s["rms_position_error_m"] < 0.04
    assert s["max_position_error_m"] < 0.12
    assert s["final_position_error_m"] < 0.01
    assert s["max_tilt_deg"] < 5.0


def test_two_runs_are_bit_identical():
    sc = Scenario(controller=ControllerConfig(law="pid", reference="step"), fault=Fault.hard_over(1, 0.2, 10.0),
                  duration_s=20.0)
    a, b = simulate(sc), simulate(sc)
    assert np.array_equal(a.data.table(), b.data.table(), equal_nan=True)
    assert a.summary["rms_position_error_m"] == b.summary["rms_position_error_m"]


def test_batch_equals_single_runs():
    sc = Scenario(controller=ControllerConfig(law="cismc", reference="step"), duration_s=30.0)
    gammas = np.array([0.0, 0.15, 0.3, 0.43, 0.6])
    acc = run_batch(sc, gammas)
    for g, a in zip(gammas, acc, strict=True):
        single = simulate(sc.with_gamma(float(g))).summary
        batch = verdict_fields(a, sc.duration_s)
        for key in batch:
            assert batch[key] == single[key], (g, key)


def test_replaying_the_record_gives_the_same_verdict(tmp_path):
    sc = Scenario(controller=ControllerConfig(law="cismc", reference="step"), fault=Fault.hard_over(1, 0.15, 10.0))
    r = simulate(sc)
    r.data.save_csv(tmp_path / "f.csv")
    back = FlightData.load_csv(tmp_path / "f.csv")
    assert np.array_equal(back.table(), r.data.table(), equal_nan=True)
    assert verdict_fields(judge(sc, back), sc.duration_s) == {k: r.summary[k] for k in verdict_fields(
        judge(sc, back), sc.duration_s)}


def test_the_fault_changes_nothing_before_its_onset():
    base = Scenario(controller=ControllerConfig(law="cismc", reference="step"), duration_s=12.0)
    a = simulate(base).data
    b = simulate(replace(base, fault=Fault.hard_over(1, 0.3, 10.0))).data
    before = a.t < 10.0
    assert np.array_equal(a.x[before], b.x[before])
    assert not np.array_equal(a.x[~before][:50], b.x[~before][:50])


def test_pid_gains_as_printed_do_not_hold_the_vehicle_without_a_fault():
    # readings #7: with the printed roll/pitch gains in N m/rad the cascade is unstable; per degree it flies.
    printed = simulate(Scenario(controller=ControllerConfig(law="pid", pid_preset="as-printed"))).summary
    assert not printed["completed"] and printed["crash"]["reason"] == "tilt beyond limit"
    per_degree = simulate(Scenario(controller=ControllerConfig(law="pid", pid_preset="per-degree"))).summary
    assert per_degree["completed"]


def run_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "quadftc", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


@pytest.mark.processes
def test_simulate_cli_writes_the_flight_directory(tmp_path):
    r = run_cli("simulate", "--controller", "pid", "--reference", "step", "--gamma", "0.3", "--out", str(tmp_path))
    assert r.returncode == 1, r.stderr  # PID crashes there under the step reading
    assert r.stdout.startswith("PID: CRASHED at t=")
    s = json.loads((tmp_path / "summary.json").read_text())
    for key in ("controller", "settings", "fault", "completed", "crash", "rms_position_error_m",
                "max_position_error_m", "max_tilt_deg", "final_position_error_m", "motor_saturation_fraction",
                "duration_s", "version"):
        assert key in s
    assert s["fault"] == {"kind": "hard-over", "motor": 1, "gamma": 0.3, "onset_s": 10.0}
    assert s["settings"]["airframe"]["d"] == 3.232e-2
    for name in ("flight.csv", "states.png", "inputs.png", "motors.png"):
        assert (tmp_path / name).stat().st_size > 1000
    data = FlightData.load_csv(tmp_path / "flight.csv")
    assert data.t[-1] == pytest.approx(s["crash"]["time_s"])


@pytest.mark.processes
@pytest.mark.parametrize(("args", "message"), [
    (["--gamma", "1.5"], "fault gamma 1.5 is out of range; allowed [0, 1]"),
    (["--fault-motor", "7", "--gamma", "0.1"], "fault motor 7 is out of range; allowed 1, 2, 3, 4"),
    (["--controller", "lqr"], "controller 'lqr' is not known; allowed: cismc, pid"),
    (["--airframe", "heavy"], "airframe 'heavy' is neither a preset nor a file"),
    (["--control-rate", "300"], "whole number of microseconds"),
    (["--mission", "/nonexistent.plan"], "no such file"),
    (["--state-noise", "ekf3"], "state noise 'ekf3' is neither a preset (none, px4-ekf, mocap) nor a YAML file"),
    (["--fault", "jammed:2"], "fault kind 'jammed' is not known"),
    (["--wind-speed", "-3"], "wind speed -3.0 is out of range; allowed [0, 50]"),
    (["--mass-scale", "0"], "mass scale 0.0 is out of range; allowed [0.1, 10]"),
    (["--seed", "-1"], "--seed -1 is out of range"),
    (["--motor-tau", "nan"], "motor tau nan is out of range"),
])
def test_simulate_cli_rejects_bad_input(args, message, tmp_path):
    r = run_cli("simulate", *args, "--out", str(tmp_path))
    assert r.returncode == 2
    assert message in r.stderr
    assert not (tmp_path / "summary.json").exists()


@pytest.mark.processes
def test_sweep_cli_json(tmp_path):
    r = run_cli("sweep", "--controller", "cismc,pid", "--gamma-min", "0.45", "--gamma-max", "0.55",
                "--resolution", "0.01", "--json", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    # Ramp reading: both survive up to just below the hover bound of Eq. (2), gamma = 0.5007 (docs/readings.md, "The
    # hover bound"), and no passive law can pass it: every gamma above the bound crashes.
    for law in ("cismc", "pid"):
        assert 0.47 <= res[law]["max_gamma_ok"] < 0.5007
        assert res[law]["first_gamma_crash"] <= 0.51
    assert (tmp_path / "survival.png").stat().st_size > 1000
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["hover_gamma_bound"] == pytest.approx(0.50071, abs=1e-5)


@pytest.mark.processes
def test_sweep_over_mass_mismatch_moves_the_hover_bound(tmp_path):
    # A plant 1.3 x heavier than the controller's model hovers at w^2 = 1.3 m g / (4 b) = 519.2, so a capped motor
    # leaves hover possible only for gamma < 1 - 519.2 / 800 = 0.351 (0.5007 at the nominal mass): the same laws,
    # the same grid, a bound moved by the mismatch alone.
    r = run_cli("sweep", "--controller", "cismc", "--over", "mass-scale=1.0,1.3", "--gamma-min", "0.3",
                "--gamma-max", "0.5", "--resolution", "0.05", "--duration", "25", "--json", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["1.0"]["cismc"]["max_gamma_ok"] == 0.45 and res["1.0"]["cismc"]["first_gamma_crash"] == 0.5
    assert res["1.3"]["cismc"]["max_gamma_ok"] == 0.3 and res["1.3"]["cismc"]["first_gamma_crash"] == 0.35
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["over"] == {"flag": "mass-scale", "values": ["1.0", "1.3"]}
    assert doc["scenarios"]["1.3"]["mismatch"]["mass_scale"] == 1.3
    bad = run_cli("sweep", "--over", "wind=3", "--out", str(tmp_path))
    assert bad.returncode == 2 and "--over 'wind=3' is not FLAG=V1,V2,..." in bad.stderr
    bad = run_cli("sweep", "--over", "turbulence=gale", "--out", str(tmp_path))
    assert bad.returncode == 2 and "--turbulence 'gale' is not allowed" in bad.stderr
