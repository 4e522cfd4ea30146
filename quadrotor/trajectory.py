"""The flight envelope: the one trajectory generator every reference of the vehicle's own modes goes through
(takeoff, reposition, hold, RTL, land, mission legs), shaped as PX4's auto flight tasks shape theirs.

PX4 (src/lib/motion_planning/VelocitySmoothing, PositionSmoothing) drives a set-point towards a target with the
velocity bounded by the cruise speed and by the speed from which the vehicle can still stop at the target with
bounded acceleration and jerk (``max_speed_from_distance``, PX4's ``computeMaxSpeedFromDistance``), and that
velocity reached along a jerk-limited acceleration profile. This kernel does the same, one control period at a
time: horizontally as one 2-D vector (so a leg is a straight line in the plane), vertically on its own with the
climb and descent speeds, and the heading with its own rate and acceleration bounds (PX4's MPC_YAWRAUTO_MAX).
A new target never resets the state: a command mid-manoeuvre starts from where the set-point (the vehicle) is and
how fast it moves, and the set-point stays continuous in position, velocity and acceleration.

The paper's timed missions (Table 3 under its readings, quadlaws.reference) do not go through here.
"""

from __future__ import annotations

import math

import numpy as np

from quadrotor.jit import borrowing_kernel

# The generator's state: set-point position, velocity, acceleration (ENU), heading (ENU yaw) and its rate.
TR_POS, TR_VEL, TR_ACC, TR_YAW, TR_YAW_RATE = 0, 3, 6, 9, 10
N_TRAJ = 11
# The goal: a position and a heading; GOAL_DESCEND != 0 makes z a descent at LIM_V_DN whatever GOAL_POS[2] says
# (PX4's landing: a velocity set-point down, no position below the ground to aim at).
GOAL_POS, GOAL_YAW, GOAL_DESCEND = 0, 3, 4
N_GOAL = 5
# The bounds (PX4 parameters, sitl_plant.params): speeds, accelerations, jerk, heading rate and acceleration.
LIM_V_XY, LIM_V_UP, LIM_V_DN, LIM_A_XY, LIM_A_Z, LIM_JERK, LIM_YAW_RATE, LIM_YAW_ACC = range(8)
N_LIM = 8


@borrowing_kernel
def max_speed_from_distance(jerk: float, accel: float, distance: float, final_speed: float) -> float:
    """The highest speed from which a jerk- and acceleration-limited braking still stops (reaches
    ``final_speed``) within ``distance`` (PX4's math::trajectory::computeMaxSpeedFromDistance)."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * distance - final_speed * final_speed
    return max(0.0, 0.5 * (-b + math.sqrt(b * b - 4.0 * c)))


@borrowing_kernel
def _accel_towards(dv: float, jerk: float, accel: float, dt: float) -> float:
    """The acceleration that closes a velocity gap ``dv`` (>= 0) without overshoot, capped at ``accel``: its decay
    at ``jerk`` to zero, in steps of ``dt``, covers exactly the gap (a^2 / 2j + a dt / 2 = dv), and no one step
    closes more than the gap."""
    jdt = jerk * dt
    a = 0.5 * (math.sqrt(jdt * jdt + 8.0 * jerk * dv) - jdt)
    return min(accel, a, dv / dt)


@borrowing_kernel
def trajectory_step(tr: np.ndarray, goal: np.ndarray, lim: np.ndarray, dt: float) -> None:
    """Advance the set-point ``tr`` by one period ``dt`` towards ``goal`` within the bounds ``lim``."""
    jerk = lim[LIM_JERK]
    da_max = jerk * dt
    # Horizontal: the speed towards the goal, then the acceleration that reaches that velocity.
    ex = goal[GOAL_POS] - tr[TR_POS]
    ey = goal[GOAL_POS + 1] - tr[TR_POS + 1]
    d = math.sqrt(ex * ex + ey * ey)
    vdx = 0.0
    vdy = 0.0
    if d > 0.0:
        speed = min(lim[LIM_V_XY], max_speed_from_distance(jerk, lim[LIM_A_XY], d, 0.0))
        vdx = ex / d * speed
        vdy = ey / d * speed
    gx = vdx - tr[TR_VEL]
    gy = vdy - tr[TR_VEL + 1]
    gap = math.sqrt(gx * gx + gy * gy)
    adx = 0.0
    ady = 0.0
    if gap > 0.0:
        a = _accel_towards(gap, jerk, lim[LIM_A_XY], dt)
        adx = gx / gap * a
        ady = gy / gap * a
    jx = adx - tr[TR_ACC]
    jy = ady - tr[TR_ACC + 1]
    jn = math.sqrt(jx * jx + jy * jy)
    if jn > da_max:
        jx *= da_max / jn
        jy *= da_max / jn
    ax = tr[TR_ACC] + jx
    ay = tr[TR_ACC + 1] + jy
    an = math.sqrt(ax * ax + ay * ay)
    if an > lim[LIM_A_XY]:  # a turn of the acceleration vector must not lengthen it past the bound
        ax *= lim[LIM_A_XY] / an
        ay *= lim[LIM_A_XY] / an
    tr[TR_ACC] = ax
    tr[TR_ACC + 1] = ay
    # Vertical: climb or descend at its own speed; a descent goal ignores the height.
    ez = goal[GOAL_POS + 2] - tr[TR_POS + 2]
    if goal[GOAL_DESCEND] != 0.0:
        vdz = -lim[LIM_V_DN]
    else:
        vmax = lim[LIM_V_UP] if ez > 0.0 else lim[LIM_V_DN]
        vdz = math.copysign(min(vmax, max_speed_from_distance(jerk, lim[LIM_A_Z], abs(ez), 0.0)), ez)
    gz = vdz - tr[TR_VEL + 2]
    adz = math.copysign(_accel_towards(abs(gz), jerk, lim[LIM_A_Z], dt), gz)
    jz = min(da_max, max(-da_max, adz - tr[TR_ACC + 2]))
    tr[TR_ACC + 2] += jz
    for k in range(3):
        tr[TR_VEL + k] += tr[TR_ACC + k] * dt
        tr[TR_POS + k] += tr[TR_VEL + k] * dt
    # Heading: the shorter way round, rate and acceleration bounded.
    e = goal[GOAL_YAW] - tr[TR_YAW]
    e = math.atan2(math.sin(e), math.cos(e))
    rate_max = lim[LIM_YAW_RATE]
    acc = lim[LIM_YAW_ACC]
    rd = math.copysign(min(rate_max, _accel_towards(abs(e), acc, math.inf, dt)), e)  # as a velocity gap
    dr = min(acc * dt, max(-acc * dt, rd - tr[TR_YAW_RATE]))
    tr[TR_YAW_RATE] += dr
    y = tr[TR_YAW] + tr[TR_YAW_RATE] * dt
    tr[TR_YAW] = math.atan2(math.sin(y), math.cos(y))


@borrowing_kernel
def trajectory_start(tr: np.ndarray, x: np.ndarray) -> None:
    """Start the set-point at the vehicle's state (x: the model's 12-vector): its position, velocity and heading,
    no acceleration, no turn rate (a command mid-manoeuvre starts from the current state)."""
    tr[TR_POS] = x[6]
    tr[TR_POS + 1] = x[8]
    tr[TR_POS + 2] = x[10]
    tr[TR_VEL] = x[7]
    tr[TR_VEL + 1] = x[9]
    tr[TR_VEL + 2] = x[11]
    tr[TR_ACC] = 0.0
    tr[TR_ACC + 1] = 0.0
    tr[TR_ACC + 2] = 0.0
    tr[TR_YAW] = math.atan2(math.sin(x[4]), math.cos(x[4]))
    tr[TR_YAW_RATE] = x[5]
