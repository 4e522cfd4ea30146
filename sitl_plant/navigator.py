"""The flight modes' set-points (PX4's navigator and its auto flight tasks, in miniature).

In the paper's timed mission the companion flies the schedule it downloads (the plant only counts the items
reached). In every other phase the plant sets the trajectory and tells the companion each control period with a
``POSITION_TARGET_LOCAL_NED`` (position, velocity, yaw; what PX4 streams as its trajectory set-point), sent in the
same datagram just before the state it applies to. A phase is a chain of goals; the set-point flies to each
through the one trajectory generator (quadrotor.trajectory: jerk-limited, within the MPC_* envelope), starting
from the vehicle's state when the mode is entered, so the set-point never jumps by more than the tracking error
and never asks for more than the envelope.

* Hold (AUTO.LOITER): the position at the command, the set-point standing (the law brakes).
* Takeoff: up to ``MIS_TAKEOFF_ALT`` at ``MPC_TKO_SPEED``, then Hold.
* Land: down at ``MPC_LAND_SPEED`` until touchdown, over the stopping point.
* RTL: up (at ``MPC_Z_V_AUTO_UP``) to ``RTL_RETURN_ALT`` if lower, across to home at ``MPC_XY_CRUISE``, then Land.
* Mission entered in the air: to the current item's point, then the timed mission from that item on.
* Reposition (``MAV_CMD_DO_REPOSITION``): to the point at ``MPC_XY_CRUISE``, then Hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from quadrotor.trajectory import (
    GOAL_DESCEND,
    GOAL_POS,
    GOAL_YAW,
    LIM_A_XY,
    LIM_A_Z,
    LIM_JERK,
    LIM_V_DN,
    LIM_V_UP,
    LIM_V_XY,
    LIM_YAW_ACC,
    LIM_YAW_RATE,
    N_GOAL,
    N_LIM,
)
from sitl_plant.params import Params

# Touchdown slower than this is a landing; faster is a crash ("ground impact")
LANDING_MAX_SPEED_M_S = 2.0
# A goal is reached when the set-point is this close to it (and the vehicle within its acceptance radius)
SETPOINT_ARRIVED_M = 0.05
# Heading acceleration of the generator, rad/s^2: PX4 has no parameter for it (its yaw set-point is slew-rate
# limited only); twice MPC_YAWRAUTO_MAX per second reaches the rate in half a second
YAW_ACC_PER_RATE = 2.0


@dataclass
class Goal:
    pos: np.ndarray  # ENU metres
    yaw: float  # ENU radians
    descend: bool = False  # z: down at MPC_LAND_SPEED until touchdown, whatever pos[2] says
    speed_xy: float | None = None  # None: MPC_XY_CRUISE
    speed_up: float | None = None  # None: MPC_Z_V_AUTO_UP
    speed_dn: float | None = None  # None: MPC_Z_V_AUTO_DN
    accept_m: float | None = None  # None: NAV_ACC_RAD


@dataclass
class Phase:
    """A chain of goals and what follows it: ``then`` "hold", "land" (a landing: touchdown ends it) or "mission"
    (the timed mission resumes at ``mission_item``)."""

    goals: list[Goal] = field(default_factory=list)
    then: str = "hold"
    mission_item: int = 0
    index: int = 0  # the goal flown to now

    @property
    def goal(self) -> Goal:
        return self.goals[min(self.index, len(self.goals) - 1)]

    @property
    def yaw(self) -> float:
        return self.goal.yaw

    def done(self) -> bool:
        return self.index >= len(self.goals)


def envelope(p: Params, speed_xy: float | None = None, speed_up: float | None = None,
             speed_dn: float | None = None) -> np.ndarray:
    """The generator's bounds from the MPC_* parameters (quadrotor.trajectory.LIM_*); the horizontal speed is
    capped at MPC_XY_VEL_MAX and the acceleration at what MPC_TILTMAX_AIR allows (g tan tilt)."""
    lim = np.zeros(N_LIM)
    tilt_acc = 9.81 * math.tan(math.radians(p["MPC_TILTMAX_AIR"]))
    lim[LIM_V_XY] = min(p["MPC_XY_CRUISE"] if speed_xy is None else speed_xy, p["MPC_XY_VEL_MAX"])
    lim[LIM_V_UP] = p["MPC_Z_V_AUTO_UP"] if speed_up is None else speed_up
    lim[LIM_V_DN] = p["MPC_Z_V_AUTO_DN"] if speed_dn is None else speed_dn
    lim[LIM_A_XY] = min(p["MPC_ACC_HOR"], tilt_acc)
    lim[LIM_A_Z] = min(p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"])
    lim[LIM_JERK] = p["MPC_JERK_AUTO"]
    lim[LIM_YAW_RATE] = math.radians(p["MPC_YAWRAUTO_MAX"])
    lim[LIM_YAW_ACC] = YAW_ACC_PER_RATE * lim[LIM_YAW_RATE]
    return lim


def goal_vector(g: Goal, out: np.ndarray) -> np.ndarray:
    out[GOAL_POS:GOAL_POS + 3] = g.pos
    out[GOAL_YAW] = g.yaw
    out[GOAL_DESCEND] = 1.0 if g.descend else 0.0
    return out


def new_goal_vector() -> np.ndarray:
    return np.zeros(N_GOAL)


def stop_distance(v: float, a: float, j: float) -> float:
    """How far a jerk-limited stop from speed ``v`` (acceleration from 0 up to ``a`` at jerk ``j`` and back) goes."""
    if v * j <= a * a:  # the deceleration peaks at sqrt(v j) below a: two jerk ramps of sqrt(v / j) each
        return v * math.sqrt(v / j)
    return v * v / (2.0 * a) + v * a / (2.0 * j)


def stopping_point(pos: np.ndarray, vel: np.ndarray, p: Params) -> np.ndarray:
    """Where a stop from ``vel`` ends (PX4's Hold brakes to a stop and holds there): horizontally along the
    velocity (one vector, as the generator brakes it), vertically on its own."""
    a_xy = min(p["MPC_ACC_HOR"], 9.81 * math.tan(math.radians(p["MPC_TILTMAX_AIR"])))
    a_z = min(p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"])
    j = p["MPC_JERK_AUTO"]
    out = np.array(pos, dtype=float)
    v = math.hypot(float(vel[0]), float(vel[1]))
    if v > 0.0:
        d = stop_distance(v, a_xy, j)
        out[0] += vel[0] / v * d
        out[1] += vel[1] / v * d
    vz = float(vel[2])
    out[2] += math.copysign(stop_distance(abs(vz), a_z, j), vz)
    return out


def takeoff(pos: np.ndarray, yaw: float, alt: float, p: Params) -> Phase:
    top = np.array([pos[0], pos[1], max(alt, pos[2])])
    return Phase([Goal(top, yaw, speed_up=p["MPC_TKO_SPEED"])], "hold")


def land(pos: np.ndarray, vel: np.ndarray, yaw: float, p: Params) -> Phase:
    stop = stopping_point(pos, vel, p)
    return Phase([Goal(np.array([stop[0], stop[1], 0.0]), yaw, descend=True)], "land")


def rtl(pos: np.ndarray, yaw: float, home: np.ndarray, return_alt: float) -> Phase:
    alt = max(pos[2], return_alt)
    return Phase([Goal(np.array([pos[0], pos[1], alt]), yaw), Goal(np.array([home[0], home[1], alt]), yaw),
                  Goal(np.array([home[0], home[1], 0.0]), yaw, descend=True)], "land")


def goto(target: np.ndarray, yaw: float, then: str = "hold", item: int = 0, accept_m: float | None = None) -> Phase:
    return Phase([Goal(np.array(target, dtype=float), yaw, accept_m=accept_m)], then, mission_item=item)


def ned(v: np.ndarray) -> tuple[float, float, float]:
    """ENU -> NED (x north, y east, z down), as LOCAL_POSITION_NED carries the position."""
    return float(v[1]), float(v[0]), float(-v[2])


def heading_yaw_ned(yaw_enu: float) -> float:
    y = math.pi / 2.0 - yaw_enu
    return math.atan2(math.sin(y), math.cos(y))
