"""The control chain: reference readings, CISMC's conditional integrator, PID, Eq. (4), the saturation filter."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadlaws.cascade import attitude_reference
from quadlaws.cismc import cismc_channel
from quadlaws.gains import GainsError, load_cismc_gains, load_pid_gains
from quadlaws.pid import pid_channel
from quadlaws.reference import mode_code, reference_at
from quadlaws.saturation import ActuatorLimits, saturation_filter
from quadrotor.airframe import load_airframe

TIMES = np.array([0.0, 10.0, 20.0, 30.0, 40.0])
POINTS = np.array([[0, 0, 0], [1.5, 0, 2], [1.5, 1.5, 2], [0, 1.5, 2], [0, 0, 2]], dtype=float)
YAWS = np.zeros(5)


def ref(t, mode):
    out = np.zeros(10)
    reference_at(t, TIMES, POINTS, YAWS, mode_code(mode), out)
    return out


def test_reference_readings_by_hand():
    assert ref(5.0, "ramp")[:6].tolist() == [0.75, 0.0, 1.0, 0.15, 0.0, 0.2]
    assert ref(25.0, "ramp")[:3].tolist() == [0.75, 1.5, 2.0]
    assert ref(5.0, "step")[:3].tolist() == [0.0, 0.0, 0.0]
    assert ref(10.0, "step")[:3].tolist() == [1.5, 0.0, 2.0]
    assert ref(5.0, "step-ahead")[:3].tolist() == [1.5, 0.0, 2.0]
    assert ref(39.9, "step-ahead")[:3].tolist() == [0.0, 0.0, 2.0]
    for mode in ("ramp", "step", "step-ahead"):
        assert ref(55.0, mode)[:6].tolist() == [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="allowed: ramp, step, step-ahead"):
        mode_code("spline")


def test_conditional_integrator_integrates_only_inside_the_boundary_layer():
    k0, k1, K, mu, dt = 1.0, 2.0, 5.0, 1.0, 0.004
    # Inside (|s| < mu): with the error held so that s stays small, sigma' = -k0 sigma + s.
    sigma = 0.0
    _, sigma = cismc_channel(0.1, 0.0, 0.0, 1.0, sigma, k0, k1, K, mu, dt)
    assert sigma == pytest.approx(dt * (k1 * 0.1))
    # Outside (|s| >> mu): sigma settles at mu / k0 and does not wind up however long the error lasts.
    sigma = 0.0
    for _ in range(20000):  # 80 s
        _, sigma = cismc_channel(50.0, 0.0, 0.0, 1.0, sigma, k0, k1, K, mu, dt)
    assert sigma == pytest.approx(mu / k0, rel=1e-6)


def test_cismc_makes_s_dot_equal_v():
    # With y'' = f0 + g0 u and the control of Eq. (7), s' = -K sat(s/mu) exactly (readings #10).
    k0, k1, K, mu, dt = 1.0, 3.0, 12.0, 1.0, 1e-6
    e1, e2, sigma, f0, g0, ydd = 0.2, -0.1, 0.05, 0.7, 261.3, 0.3
    u, sigma_next = cismc_channel(e1, e2, f0 - ydd, g0, sigma, k0, k1, K, mu, dt)
    s = k0 * sigma + k1 * e1 + e2
    e2dot = f0 + g0 * u - ydd
    sdot = k0 * (sigma_next - sigma) / dt + k1 * e2 + e2dot
    assert sdot == pytest.approx(-K * max(-1.0, min(1.0, s / mu)), rel=1e-9)


def test_pid_by_hand():
    u, integral = pid_channel(0.5, -0.2, 1.0, 2.0, 0.1, 1.0, 0.004)
    assert integral == pytest.approx(1.002)
    assert u == pytest.approx(2.0 * 0.5 + 0.1 * 1.002 - 1.0 * 0.2)


def test_eq4_inverts_the_thrust_direction():
    for phi, theta, psi in ((0.1, -0.2, 0.3), (-0.3, 0.25, -1.0), (0.0, 0.4, 0.0)):
        ux = math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi)
        uy = math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi)
        pd, td, clips = attitude_reference(ux, uy, psi)
        assert (pd, td, clips) == (pytest.approx(phi), pytest.approx(theta), 0)
    _, _, clips = attitude_reference(3.0, 0.0, 0.0)
    assert clips == 1


AF = load_airframe("paper")
LIM = ActuatorLimits.paper(AF)


def test_limits_are_the_papers():
    mg = AF.m * AF.g
    assert LIM.hi == (2 * mg, mg, mg, 2 * AF.d * 800) and LIM.lo == (0.0, -mg, -mg, -2 * AF.d * 800)
    assert LIM.rate == (20 * 2 * mg, 10 * mg, 10 * mg, 60 * AF.d * 800)


ODD = st.sampled_from([math.nan, math.inf, -math.inf])


@given(st.lists(st.lists(st.floats(-1e6, 1e6) | ODD, min_size=4, max_size=4),
                min_size=1, max_size=60), st.sampled_from([0.001, 0.004, 0.02]), st.floats(1.0, 1000.0))
@settings(max_examples=150, deadline=None)
def test_saturation_filter_never_exceeds_its_limits(commands, dt, tau):
    lim = ActuatorLimits.paper(AF, tau).vector()
    u = np.zeros(4)
    for c in commands:
        before = u.copy()
        saturation_filter(np.array(c), u, lim, dt)
        assert np.all(u >= lim[0:4]) and np.all(u <= lim[4:8])
        assert np.all(np.abs(u - before) <= lim[8:12] * dt * (1 + 1e-12))


def test_saturation_filter_is_first_order_below_the_rate_limit():
    lim = LIM.vector()
    u = np.zeros(4)
    saturation_filter(np.array([0.0, 0.01, 0.0, 0.0]), u, lim, 0.004)
    assert u[1] == pytest.approx(0.01 * (1 - math.exp(-50 * 0.004)))


def test_table4_gains_and_pid_readings():
    g = load_cismc_gains()
    assert g[0].tolist() == [1, 2, -5, 15] and g[5].tolist() == [1, 20, 10, 1]
    per_degree = load_pid_gains("per-degree").gains
    assert per_degree[3].tolist() == pytest.approx([0.03 * 180 / math.pi, 0.0, 0.005 * 180 / math.pi])
    assert load_pid_gains("as-printed").gains[4].tolist() == [0.03, 0.0, 0.005]  # theta = phi row (readings #6)
    assert load_pid_gains("as-printed-theta-20-12-2").gains[4].tolist() == [20, 12, 2]
    with pytest.raises(GainsError, match="PID preset 'x' is not known; allowed: per-degree"):
        load_pid_gains("x")
