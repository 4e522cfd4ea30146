"""The flight envelope's trajectory generator (quadrotor/trajectory.py) against hand-derived values, and the built-in
laws flying it in-process to a point 500 m away."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadlaws.controller import Controller, ControllerConfig
from quadrotor.airframe import load_airframe
from quadrotor.mission import MissionError, MissionItem, Schedule
from quadrotor.mission_items import is_timed, validate_vehicle_item
from quadrotor.physics import Vehicle
from quadrotor.trajectory import (
    N_GOAL,
    N_TRAJ,
    TR_ACC,
    TR_POS,
    TR_VEL,
    TR_YAW,
    max_speed_from_distance,
    trajectory_start,
    trajectory_step,
)
from sitl_plant import navigator as nav
from sitl_plant.params import Params

DT = 0.004


def run(goal: tuple[float, ...], periods: int, tr: np.ndarray | None = None,
        lim: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fly the generator; returns its final state and the (periods, N_TRAJ) history."""
    tr = np.zeros(N_TRAJ) if tr is None else tr
    g = np.zeros(N_GOAL)
    g[:len(goal)] = goal
    lim = nav.envelope(Params()) if lim is None else lim
    hist = np.empty((periods, N_TRAJ))
    for k in range(periods):
        trajectory_step(tr, g, lim, DT)
        hist[k] = tr
    return tr, hist


def test_stopping_speed_is_pxs_closed_form() -> None:
    # b = 4 a^2 / j = 9, c = -2 a d = -18: (-9 + sqrt(81 + 72)) / 2
    assert max_speed_from_distance(4.0, 3.0, 3.0, 0.0) == pytest.approx((-9 + math.sqrt(153)) / 2, rel=1e-12)
    assert max_speed_from_distance(4.0, 3.0, 0.0, 0.0) == 0.0


def test_a_long_leg_stays_in_the_envelope_and_stops_on_the_point() -> None:
    p = Params()
    _, h = run((500.0, -300.0, 40.0, 2.0), 60_000)
    v_xy = np.hypot(h[:, TR_VEL], h[:, TR_VEL + 1])
    a_xy = np.hypot(h[:, TR_ACC], h[:, TR_ACC + 1])
    jerk = np.abs(np.diff(h[:, TR_ACC:TR_ACC + 3], axis=0)).max() / DT
    # cruises at 5 m/s, never above (but for the discrete steps' rounding, a few micrometres per second)
    assert v_xy.max() == pytest.approx(p["MPC_XY_CRUISE"], rel=1e-5)
    assert a_xy.max() <= p["MPC_ACC_HOR"] * (1 + 1e-9)
    assert h[:, TR_VEL + 2].max() <= p["MPC_Z_V_AUTO_UP"] * (1 + 1e-5)
    assert jerk <= p["MPC_JERK_AUTO"] * (1 + 1e-6)
    # a straight line in the plane (the horizontal is one vector), no overshoot, at rest on the point
    assert np.abs(h[:, TR_POS + 1] / h[:, TR_POS].clip(1e-9) + 0.6)[1000:].max() < 1e-6
    assert h[:, TR_POS].max() <= 500.0 + 1e-6
    assert np.allclose(h[-1, TR_POS:TR_POS + 3], (500.0, -300.0, 40.0), atol=1e-6)
    assert np.abs(h[-1, TR_VEL:TR_VEL + 3]).max() < 1e-6
    # the heading turns at MPC_YAWRAUTO_MAX at most
    rate = np.abs(np.diff(h[:, TR_YAW])) / DT
    assert rate.max() <= math.radians(p["MPC_YAWRAUTO_MAX"]) * (1 + 1e-6)
    assert h[-1, TR_YAW] == pytest.approx(2.0, abs=1e-6)


def test_from_rest_the_speed_builds_up_at_the_jerk() -> None:
    _, h = run((3.0, 0.0, 0.0), 40)
    k = np.arange(1, 41)
    assert np.allclose(h[:, TR_VEL], 4.0 * DT * DT * k * (k + 1) / 2, rtol=1e-12)  # v = j dt^2 k (k + 1) / 2


def test_a_descent_goal_comes_down_at_the_landing_speed() -> None:
    p = Params()
    lim = nav.envelope(p)
    lim[2] = p["MPC_LAND_SPEED"]
    tr = np.zeros(N_TRAJ)
    tr[TR_POS + 2] = 5.0
    _, h = run((0.0, 0.0, 0.0, 0.0, 1.0), 2000, tr, lim)
    vz = h[:, TR_VEL + 2]
    assert vz.min() >= -0.7 * (1 + 1e-5) and np.abs(vz[500:] + 0.7).max() < 1e-5


def test_a_new_command_starts_from_the_vehicles_state() -> None:
    x = np.zeros(12)
    x[6], x[7], x[8], x[9], x[10], x[11], x[4], x[5] = 1.0, 4.0, 2.0, -1.0, 3.0, 0.5, 7.0, 0.2
    tr = np.full(N_TRAJ, np.nan)
    trajectory_start(tr, x)
    assert list(tr[TR_POS:TR_POS + 3]) == [1.0, 2.0, 3.0] and list(tr[TR_VEL:TR_VEL + 3]) == [4.0, -1.0, 0.5]
    assert list(tr[TR_ACC:TR_ACC + 3]) == [0.0, 0.0, 0.0] and tr[TR_YAW] == pytest.approx(7.0 - 2 * math.pi)
    # a stop aimed at the stopping point of that velocity (a jerk-limited stop from 4.1 m/s: 4.2 m on; what
    # Land descends over): the set-point ends there, overshooting by millimetres at most
    p = Params()
    goal = nav.stopping_point(tr[TR_POS:TR_POS + 3], tr[TR_VEL:TR_VEL + 3], p)
    out, h = run((*goal, 0.0), 5000, tr.copy())
    assert nav.stop_distance(math.hypot(4.0, 1.0), 3.0, 4.0) == pytest.approx(17 / 6 + math.sqrt(17) * 3 / 8)
    assert h[:, TR_POS].max() < goal[0] + 0.01 and np.diff(h[:, TR_POS]).min() / DT > -0.005
    assert out[TR_POS] == pytest.approx(goal[0], abs=1e-4)


@pytest.mark.parametrize("law", ["cismc", "pid", "aftc"])
def test_each_builtin_law_flies_a_500_m_goto_within_the_envelope(law: str) -> None:
    af = load_airframe("paper")
    v = Vehicle(af)
    x0 = np.zeros(12)
    x0[10] = 2.5
    v.reset(x0)
    ctl = Controller(af, Schedule(np.array([0.0]), np.zeros((1, 3)), np.zeros(1)), ControllerConfig(law=law), DT)
    tr = np.zeros(N_TRAJ)
    trajectory_start(tr, v.x)
    g = np.array([-500.0, 0.0, 20.0, math.pi / 2, 0.0])
    lim = nav.envelope(Params())
    tilt = 0.0
    for _ in range(round(130 / DT)):
        trajectory_step(tr, g, lim, DT)
        ctl.update(0.0, v.x.copy(), None, (tr[0:3].copy(), tr[3:6].copy(), float(tr[TR_YAW])))
        v.step(ctl.w2_normalised * af.w2_max)
        assert not v.crashed, v.crash_reason
        tilt = max(tilt, abs(v.x[0]), abs(v.x[2]))
    assert math.dist((v.x[6], v.x[8], v.x[10]), (-500.0, 0.0, 20.0)) < 0.1
    assert math.degrees(tilt) < Params()["MPC_TILTMAX_AIR"]


def test_the_square_is_timed_and_a_px4_mission_is_not() -> None:
    wp = MissionItem.waypoint
    square = [wp(i, 47.39, 8.54, 2.0, hold_s=10.0 if i < 4 else 0.0) for i in range(5)]
    assert is_timed(square)
    assert not is_timed([wp(0, 47.39, 8.54, 2.0), wp(1, 47.39, 8.54, 2.0)])  # no holds: QGC's and MAVSDK's
    speed = MissionItem(2, 178, 2, 1.0, 3.0, -1.0, 0.0, 0, 0, math.nan)
    assert not is_timed([*square[:2], speed])
    validate_vehicle_item(speed)
    with pytest.raises(MissionError, match=r"mission item 2: command 84 \(NAV_VTOL_TAKEOFF\) is not supported"):
        validate_vehicle_item(MissionItem(2, 84, 3, 0.0, 0.0, 0.0, 0.0, 0, 0, 10.0))
