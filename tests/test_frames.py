"""Frames (ENU/FLU <-> NED/FRD, Euler rates <-> body rates), geodetic and the wire codec: exact round trips."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadrotor import frames, wire
from quadrotor.geodetic import Home, enu_to_geodetic, geodetic_to_enu

angle = st.floats(-3.1, 3.1)
tilt = st.floats(-1.4, 1.4)
rate = st.floats(-10, 10)


@given(angle, tilt, angle)
@settings(max_examples=200, deadline=None)
def test_euler_enu_to_ned_is_the_rotation_matrix_conversion(phi, theta, psi):
    r_enu = frames.rotation_zyx(phi, theta, psi)
    r_ned = frames.rotation_enu_to_ned(r_enu)
    roll, pitch, yaw = frames.euler_enu_to_ned(phi, theta, psi)
    assert np.allclose(frames.rotation_zyx(roll, pitch, yaw), r_ned, atol=1e-12)
    back = frames.euler_ned_to_enu(roll, pitch, yaw)
    assert np.allclose(frames.rotation_zyx(*back), r_enu, atol=1e-12)


@given(angle, tilt, rate, rate, rate)
@settings(max_examples=200, deadline=None)
def test_body_rates_round_trip(phi, theta, dphi, dtheta, dpsi):
    p, q, r = frames.body_rates_from_euler_rates(phi, theta, dphi, dtheta, dpsi)
    assert np.allclose(frames.euler_rates_from_body_rates(phi, theta, p, q, r), (dphi, dtheta, dpsi), atol=1e-9)


def test_body_rates_are_exact_not_small_angle():
    # Pure yaw rate at 60 deg pitch: p = -sin(theta) psi' (a small-angle conversion would give p = 0).
    p, q, r = frames.body_rates_from_euler_rates(0.0, math.radians(60), 0.0, 0.0, 1.0)
    assert (p, q, r) == pytest.approx((-math.sin(math.radians(60)), 0.0, 0.5))


@given(angle, tilt, angle)
@settings(max_examples=200, deadline=None)
def test_quaternion_round_trip(roll, pitch, yaw):
    q = frames.quaternion_from_euler(roll, pitch, yaw)
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    assert np.allclose(frames.rotation_zyx(*frames.euler_from_quaternion(q)), frames.rotation_zyx(roll, pitch, yaw),
                       atol=1e-9)


def test_wrap_pi_range():
    assert frames.wrap_pi(math.pi) == math.pi
    assert frames.wrap_pi(-math.pi) == math.pi
    assert frames.wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert frames.wrap_pi(-7.0) == pytest.approx(-7.0 + 2 * math.pi)


@given(st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(-100, 500))
@settings(max_examples=100, deadline=None)
def test_geodetic_round_trip(e, n, u):
    home = Home()
    lat, lon, alt = enu_to_geodetic(e, n, u, home)
    assert np.allclose(geodetic_to_enu(lat, lon, alt, home), (e, n, u), atol=1e-6)


def test_geodetic_north_and_east_by_hand():
    home = Home(0.0, 0.0, 0.0)
    lat, lon, _ = enu_to_geodetic(0.0, 1000.0, 0.0, home)
    # at the equator one degree of latitude is 110.574 km (WGS-84 meridian arc)
    assert lat == pytest.approx(1000.0 / 110574.3, rel=1e-4) and lon == pytest.approx(0.0, abs=1e-12)
    lat, lon, _ = enu_to_geodetic(1000.0, 0.0, 0.0, home)
    assert lon == pytest.approx(1000.0 / 111319.5, rel=1e-4)


def test_hovering_at_two_metres_is_minus_two_down():
    x = np.zeros(12)
    x[10] = 2.0
    x[6], x[8] = 1.5, 0.5  # 1.5 m east, 0.5 m north
    x[4] = 0.0  # facing east
    f = wire.encode_standard(x)
    assert f["z"] == -2.0 and f["x"] == 0.5 and f["y"] == 1.5
    assert f["yaw"] == pytest.approx(math.pi / 2)  # ENU yaw 0 (east) is a compass heading of 90 degrees
    h = wire.encode_hil(x, Home())
    assert h.alt == round((488.0 + 2.0) * 1000)


@given(st.lists(st.floats(-1.0, 1.0), min_size=12, max_size=12))
@settings(max_examples=200, deadline=None)
def test_wire_round_trip_is_float32_close(vals):
    x = np.array(vals)
    m = wire.measure(x, "standard", Home())
    assert np.allclose(m, x, atol=2e-6)
    assert np.array_equal(wire.decode_standard(wire.encode_standard(x)), m)  # the daemons' path == the lab's
    h = wire.measure(x, "hil", Home())
    assert np.allclose(h[[0, 2, 4]], x[[0, 2, 4]], atol=1e-5)
    assert np.allclose(h[[6, 8, 10]], x[[6, 8, 10]], atol=0.01)  # 1e-7 deg, 1 mm
    assert np.allclose(h[[7, 9, 11]], x[[7, 9, 11]], atol=0.0051)  # 1 cm/s
