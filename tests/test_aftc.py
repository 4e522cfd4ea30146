"""The active fault-tolerant law (docs/aftc.md): fault detection, constrained allocation, relaxed yaw, whole flights."""

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadftc.lab.batch import run_batch
from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import simulate
from quadftc.lab.verdict import verdict_fields
from quadlaws.aftc import AftcConfigError, load_aftc_config, relaxed_hover
from quadlaws.allocation import allocate
from quadlaws.controller import ControllerConfig
from quadrotor.airframe import load_airframe
from quadrotor.esc import esc_rpm, w2_from_rpm
from quadrotor.fault import Fault
from quadrotor.mixer import mixer_matrix

ROOT = Path(__file__).resolve().parents[1]
PHYSICAL = load_airframe("physical")
# Stated detection time: within 0.05 s of the first control period in which the faulty motor is commanded above
# its cap by more than the detection threshold (a cap the motor is never asked to pass cannot be seen; at the
# corner of the square at 10 s the thrust dips, so for gamma = 0.6 that moment comes ~0.07 s after the onset).
# Measured: 0.008 s after onset at 250 Hz ESC telemetry, 0.004-0.008 s for the residual (gamma >= 0.7).
DETECTION_WITHIN_S = 0.05


def residual_config(tmp_path: Path) -> str:
    text = (ROOT / "configs/controllers/aftc.yaml").read_text().replace("  source: esc ", "  source: residual ")
    path = tmp_path / "aftc-residual.yaml"
    path.write_text(text)
    assert load_aftc_config(path).source == "residual"
    return str(path)


def aftc_flight(gamma: float, motor: int = 1, airframe: str = "physical", duration: float = 12.0,
                onset: float = 10.0, aftc: str | None = None):
    sc = Scenario(airframe=airframe, controller=ControllerConfig(law="aftc", aftc=aftc), duration_s=duration,
                  fault=Fault.hard_over(motor, gamma, onset) if gamma > 0 else Fault())
    return simulate(sc)


def test_esc_field_is_the_plants_formula():
    # sitl_plant/telemetry.py: rpm = round(sqrt(w2) * 60 / (2 pi)); 800 -> 270.09 -> 270, 399.4 -> 190.85 -> 191.
    assert esc_rpm(800.0) == 270.0
    assert esc_rpm(399.44) == 191.0
    assert esc_rpm(-5.0) == 0.0
    assert w2_from_rpm(270.0) == pytest.approx((270.0 * 2.0 * math.pi / 60.0) ** 2)
    for w2 in np.linspace(0.0, 800.0, 97):
        assert esc_rpm(float(w2)) == round(math.sqrt(w2) * 60.0 / (2.0 * math.pi))


@pytest.mark.parametrize("source", ["esc", "residual"])
@pytest.mark.parametrize(("motor", "gamma"), [(1, 0.6), (1, 0.8), (1, 0.95), (3, 0.7), (2, 0.9)])
def test_fdi_finds_the_motor_and_its_cap(tmp_path, source, motor, gamma):
    cfg = residual_config(tmp_path) if source == "residual" else None
    r = aftc_flight(gamma, motor, aftc=cfg)
    s, d = r.summary, r.data
    det = s["aftc"][source]
    assert det is not None, s["aftc"]
    assert det["motor"] == motor
    assert abs(det["gamma_estimate"] - gamma) <= 0.05
    conf = load_aftc_config(cfg)
    threshold = conf.esc_threshold_w2 if source == "esc" else conf.residual_threshold_w2
    n = 2 if source == "esc" else 1  # the debounce: two consecutive ESC samples; one period of the residual
    over = (d.t >= 10.0) & (d.w2_cmd[:, motor - 1] > d.w2_cap[:, motor - 1] + threshold)
    visible = next(d.t[i] for i in range(len(over) - n) if over[i:i + n].all())
    assert visible < det["time_s"] <= visible + DETECTION_WITHIN_S
    assert s["aftc"]["detected"] == det  # the configured source is the one acted on
    assert s["aftc"]["mode"] == "relaxed-yaw"  # every cap here is below the hover w^2 399.4


def test_fdi_estimates_are_tight_with_esc_telemetry():
    # ESC rpm quantisation: w = rpm * 2 pi / 60 is within 0.052 of the truth, so w^2 within ~3 units (0.004).
    for gamma in (0.55, 0.75, 0.9):
        det = aftc_flight(gamma).summary["aftc"]["esc"]
        assert abs(det["gamma_estimate"] - gamma) < 0.005


@pytest.mark.parametrize(("airframe", "reference"), [("physical", "ramp"), ("paper", "ramp"), ("physical", "step"),
                                                     ("physical", "step-ahead"), ("consistent-d", "ramp")])
def test_no_false_detection_in_a_no_fault_square(airframe, reference):
    sc = Scenario(airframe=airframe, controller=ControllerConfig(law="aftc", reference=reference))
    s = simulate(sc).summary
    assert s["completed"]
    assert s["aftc"]["esc"] is None and s["aftc"]["residual"] is None and s["aftc"]["detected"] is None
    assert s["aftc"]["mode"] == "passive"
    # Undetected, aftc is CISMC to the bit: the same verdict, not just a similar one.
    c = simulate(sc.with_controller("cismc")).summary
    for key in ("rms_position_error_m", "max_position_error_m", "max_tilt_deg", "final_position_error_m"):
        assert s[key] == c[key]


@pytest.mark.parametrize("gamma", [0.0, 0.9])
def test_residual_detector_with_the_hil_state_source(tmp_path, gamma):
    # HIL_STATE_QUATERNION carries velocity in whole cm/s: differenced at 250 Hz that is 2.5 m/s^2 of noise, so the
    # residual works on the (float32) rates only and must neither false-alarm nor miss.
    sc = Scenario(airframe="physical", controller=ControllerConfig(law="aftc", aftc=residual_config(tmp_path)),
                  state_source="hil", fault=Fault.hard_over(1, gamma, 10.0) if gamma else Fault())
    s = simulate(sc).summary
    assert s["completed"]
    det = s["aftc"]["residual"]
    if gamma == 0.0:
        assert det is None and s["aftc"]["esc"] is None
    else:
        assert det["motor"] == 1 and abs(det["gamma_estimate"] - gamma) < 0.01 and det["time_s"] < 10.01


def test_a_fault_the_motor_never_meets_is_not_reported():
    # gamma = 0.15 caps motor 1 at 680, which the ramp square never commands: nothing to detect, CISMC flies.
    s = aftc_flight(0.15, duration=60.0).summary
    assert s["completed"] and s["aftc"]["detected"] is None


def test_a_fault_before_take_off_leaves_the_vehicle_standing_until_it_climbs():
    """The step reference holds the first point (the ground) for 10 s. Motor 1 hard-over at 1 s: aftc detects it
    and gives up yaw, and its allocation makes a yaw torque of ~42 N m (paper's d). On the ground the vehicle does
    not turn; it crashes once it climbs (a tilt, in the air), not in a spin on the ground that the printed drag
    drives to a non-finite state by 1.09 s, as it did while a rounding-level float let it turn."""
    sc = Scenario(airframe="paper", controller=ControllerConfig(law="aftc", reference="step"), duration_s=10.5,
                  fault=Fault.hard_over(1, 0.9, 1.0))
    r = simulate(sc)
    s = r.summary
    assert s["aftc"]["detected"]["motor"] == 1 and s["aftc"]["detected"]["time_s"] < 1.05
    ground = r.data.t < 10.0
    assert np.all(r.data.x[ground, 4] == 0.0) and np.all(r.data.x[ground, 5] == 0.0)  # no turn on the ground
    assert np.all(r.data.x[ground, 10] < 1e-6)
    assert s["crash"]["reason"] == "tilt beyond limit" and 10.0 < s["crash"]["time_s"] < 10.5


def test_relaxed_yaw_holds_hover_at_gamma_08():
    # The square ends in a hover at [0, 0, 2] from 40 s; motor 1 loses 80 % of its w^2 at 45 s.
    r = aftc_flight(0.8, duration=60.0, onset=45.0)
    s, d = r.summary, r.data
    assert s["completed"], s["crash"]
    assert s["aftc"]["mode"] == "relaxed-yaw"
    late = (d.t >= 52.0) & np.isfinite(d.w2_cmd[:, 0])  # the last row is the end state, no command
    err = np.sqrt(d.x[late, 6] ** 2 + d.x[late, 8] ** 2 + (d.x[late, 10] - 2.0) ** 2)
    assert err.max() < 0.05
    assert np.degrees(np.abs(d.x[late][:, [0, 2]])).max() < 2.0
    # It spins at the steady rate where the drag -k psi'|psi'| balances the yaw moment 2 d (c - w) of the
    # relaxed hover with c = the estimated cap less the margin (hand value for c = 158.8: w = 640.1, r = -7.48).
    est = s["aftc"]["detected"]["cap_w2"]
    cap = est - load_aftc_config().cap_margin_w2 * math.sqrt(est / 800.0)  # the margin scales with w
    rh = relaxed_hover(PHYSICAL, 0.8, cap=cap)
    assert rh.steady_spin == pytest.approx(-math.sqrt(2 * PHYSICAL.d * (rh.w - cap) / PHYSICAL.kfaz))
    assert np.mean(d.x[late, 5]) == pytest.approx(rh.steady_spin, rel=0.01)
    # and the commanded w^2 is the relaxed hover: motors 1 and 3 at c, 2 and 4 at w (to within the tilt control).
    w2 = d.w2_cmd[late].mean(axis=0)
    assert w2 == pytest.approx([cap, rh.w, cap, rh.w], abs=6.0)
    after = (d.t >= 45.1) & np.isfinite(d.w2_cmd[:, 0])
    assert (d.w2_cmd[after, 0] <= cap + 1e-9).all()


def test_relaxed_hover_numbers():
    # docs/aftc.md: w = m g / (2 b) - c <= 800 for every c >= 0; physical: moment 2 d (c - w), steady spin sqrt(|M|/k).
    for gamma in (0.6, 0.9, 1.0):
        rh = relaxed_hover(PHYSICAL, gamma)
        assert rh.c == pytest.approx((1 - gamma) * 800)
        assert rh.w == pytest.approx(0.486 * 9.81 / (2 * 2.984e-3) - rh.c)
        assert rh.w <= 800.0
        assert rh.yaw_moment == pytest.approx(2 * 3.232e-5 * (rh.c - rh.w))
    assert relaxed_hover(PHYSICAL, 0.9).steady_spin == pytest.approx(-8.61, abs=0.01)
    assert relaxed_hover(PHYSICAL, 1.0).steady_spin == pytest.approx(-9.63, abs=0.01)
    # paper / consistent-d: drag -k psi'^2 has no sign, the negative moment has no steady spin.
    assert relaxed_hover(load_airframe("paper"), 0.9).steady_spin is None
    assert relaxed_hover(load_airframe("paper"), 0.9).yaw_moment == pytest.approx(-41.3, abs=0.05)


B, LB, D = PHYSICAL.b, PHYSICAL.l * PHYSICAL.b, PHYSICAL.d
MIX = mixer_matrix(PHYSICAL)
cap_st = st.floats(0.0, 800.0)


@settings(max_examples=400, deadline=None)
@given(st.floats(-2.0, 15.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.2, 0.2),
       st.tuples(cap_st, cap_st, cap_st, cap_st))
def test_allocation_never_commands_outside_the_limits(f, tphi, ttheta, tpsi, caps):
    out = np.zeros(4)
    c = np.array(caps)
    allocate(np.array([f, tphi, ttheta, tpsi]), c.copy(), B, LB, D, out)
    assert np.all(out >= 0.0) and np.all(out <= c)
    # Thrust has the first priority: met exactly whenever the caps allow it.
    if 0.0 <= f <= B * c.sum():
        assert MIX[0] @ out == pytest.approx(f, rel=1e-9, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(st.tuples(cap_st, cap_st, cap_st, cap_st), st.tuples(*(st.floats(0.0, 1.0, allow_subnormal=False),) * 4))
def test_allocation_is_exact_when_the_demand_is_feasible(caps, frac):
    c = np.array(caps)
    w = c * np.array(frac)
    u = MIX @ w
    out = np.zeros(4)
    allocate(u, c.copy(), B, LB, D, out)
    assert out == pytest.approx(w, abs=1e-6)  # Eq. (2) is invertible: the demand is met by exactly these w^2


def test_allocation_gives_yaw_up_first():
    # Relaxed hover by hand: cap 80 on motor 1, F = m g, no torque asked: w1 = w3 = 80, w2 = w4 = 718.87.
    out = np.zeros(4)
    flags = allocate(np.array([0.486 * 9.81, 0.0, 0.0, 0.0]), np.array([80.0, 800.0, 800.0, 800.0]), B, LB, D, out)
    assert flags == 4  # only yaw gave way
    assert out == pytest.approx([80.0, 718.87, 80.0, 718.87], abs=0.01)
    # Pitch beyond what motor 1 can give (D13 = w3 - w1 >= -80) is cut, thrust kept.
    allocate(np.array([0.486 * 9.81, 0.0, -LB * 200.0, 0.0]), np.array([80.0, 800.0, 800.0, 800.0]), B, LB, D, out)
    assert out[2] - out[0] == pytest.approx(-80.0, abs=1e-6)
    assert MIX[0] @ out == pytest.approx(0.486 * 9.81)


def test_batch_equals_single_runs_for_aftc():
    sc = Scenario(airframe="physical", controller=ControllerConfig(law="aftc"), duration_s=20.0)
    gammas = np.array([0.0, 0.6, 0.9, 0.97])
    acc = run_batch(sc, gammas)
    for g, a in zip(gammas, acc, strict=True):
        single = simulate(sc.with_gamma(float(g))).summary
        batch = verdict_fields(a, sc.duration_s)
        for key in batch:
            assert batch[key] == single[key], (g, key)


def test_aftc_flies_past_the_hover_bound_where_cismc_and_pid_fall():
    # The goal on a coarse grid (the full sweep is in docs/aftc.md): physical airframe, motor 1 at 10 s.
    sc = Scenario(airframe="physical")
    gammas = np.array([0.0, 0.45, 0.55, 0.9])
    res = {law: [verdict_fields(a, 60.0) for a in run_batch(sc.with_controller(law), gammas)]
           for law in ("cismc", "pid", "aftc")}
    for law in ("cismc", "pid"):
        assert [r["completed"] for r in res[law]] == [True, True, False, False], law
    assert all(r["completed"] for r in res["aftc"])
    assert all(r["rms_position_error_m"] <= 0.3 for r in res["aftc"])
    assert res["aftc"][0]["rms_position_error_m"] <= 1.1 * res["cismc"][0]["rms_position_error_m"]


@pytest.mark.processes
def test_simulate_cli_with_aftc(tmp_path):
    env = {"PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "quadftc", "simulate", "--controller", "aftc", "--airframe", "physical",
                        "--gamma", "0.9", "--duration", "15", "--no-plots", "--json", "--out", str(tmp_path / "f")],
                       capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["controller"] == "aftc" and s["aftc"]["detected"]["motor"] == 1
    assert s["settings"]["aftc"]["source"] == "esc"
    bad = subprocess.run([sys.executable, "-m", "quadftc", "simulate", "--controller", "aftc", "--aftc-config",
                          str(tmp_path / "missing.yaml")], capture_output=True, text=True, timeout=60, cwd=ROOT,
                         env=env)
    assert bad.returncode == 2
    assert "missing.yaml" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_bad_aftc_config_names_the_key(tmp_path):
    p = tmp_path / "a.yaml"
    p.write_text("fdi:\n  source: telepathy\n")
    with pytest.raises(AftcConfigError, match="telepathy"):
        load_aftc_config(p)
    p.write_text("reconfiguration:\n  yaw_margn: 0.1\n")
    with pytest.raises(AftcConfigError, match="yaw_margn"):
        load_aftc_config(p)


def test_sweep_reports_detection_per_gamma():
    from quadftc.lab.sweep import sweep

    res = sweep(replace(Scenario(airframe="physical"), duration_s=15.0), ["aftc"], np.array([0.0, 0.9]),
                show_progress=False)["aftc"]
    assert res["aftc"][0]["detected"] is None
    assert res["aftc"][1]["detected"]["motor"] == 1
    assert abs(res["aftc"][1]["detected"]["gamma_estimate"] - 0.9) < 0.01


@pytest.mark.processes
def test_fly_through_the_stack_equals_simulate(tmp_path):
    # sitl_plant + companion as processes, lockstep: the ESC telemetry crosses MAVLink (ESC_TELEMETRY_1_TO_4 at the
    # rate the companion asks for) and the flight is simulate's to the bit, detection and relaxed yaw included.
    from quadftc.cli import build_parser
    from quadftc.lab.flight_data import FlightData
    from quadftc.lab.scenario import scenario_from_args

    argv = ["--controller", "aftc", "--airframe", "physical", "--gamma", "0.9", "--duration", "12"]
    out = tmp_path / "fly"
    r = subprocess.run([sys.executable, "-m", "quadftc", "fly", *argv, "--out", str(out), "--no-plots",
                        "--no-progress", "--wall-timeout", "100"], capture_output=True, text=True, timeout=150,
                       cwd=ROOT, env={"PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr[-2000:]
    ref = simulate(scenario_from_args(build_parser().parse_args(["simulate", *argv])))
    assert ref.summary["aftc"]["detected"]["motor"] == 1 and ref.summary["aftc"]["mode"] == "relaxed-yaw"
    a, b = ref.data.table(), FlightData.load_csv(out / "flight.csv").table()
    assert a.shape == b.shape
    assert ((a == b) | (np.isnan(a) & np.isnan(b))).all()
    spin = b[b[:, 0] > 11.5, 6]  # psi rate column of x (t, then the 12 states)
    assert spin.max() < -5.0  # it gave yaw up: spinning
