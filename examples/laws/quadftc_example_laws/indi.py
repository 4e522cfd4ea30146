"""indi: incremental nonlinear dynamic inversion of the attitude loop with a fault-aware allocation.

The attitude loop asks for angular accelerations nu (PD on the attitude, with the rotating references'
derivatives when the vehicle spins) and inverts the rotational dynamics incrementally (Smeur, Chu & de Croon,
"Adaptive incremental nonlinear dynamic inversion for attitude control of micro air vehicles", JGCD 2016):

    tau = tau_0 + I (nu - dw_f)

tau_0 is the torque the motors actually gave (Eq. 2 of the applied w^2 the ESC telemetry reports) and dw_f the
measured angular acceleration, both through the same low-pass filter. Whatever the model leaves out -- drag,
gyroscopic terms, a motor that no longer gives what it is told -- is in dw_f, so the law does not need it.

The output is motor w^2 (``output="w2"``): the law allocates itself, within the motor limits it estimates from
the ESC telemetry (a motor whose applied speed stays below its command is capped at what it gives), ranking
thrust, then roll/pitch, then yaw (quadftc's constrained allocation, quadlaws.allocation). When the caps leave
no yaw authority the vehicle spins and the position loop's tilt is inverted at the measured yaw, as Sun et al.
fly a quadrotor that has lost a rotor (Sun, Wang, Smeur, de Croon et al., "Incremental nonlinear fault-tolerant
control of a quadrotor with complete loss of two opposing rotors", IEEE T-RO 2021; "Upset recovery control for
quadrotors subjected to a complete rotor failure from large initial disturbances", ICRA 2020).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadlaws.aftc import relaxed_reference_derivatives
from quadlaws.allocation import allocate
from quadlaws.law import Law, LawContext
from quadrotor.esc import w2_from_rpm
from quadrotor.jit import kernel

_POS = {"allowed": (0.0, 1e5)}


@dataclass(frozen=True)
class IndiGains:
    kp_xy: float = field(default=2.0, metadata=_POS)
    kd_xy: float = field(default=2.8, metadata=_POS)
    kp_z: float = field(default=4.0, metadata=_POS)
    kd_z: float = field(default=4.0, metadata=_POS)
    kp_att: float = field(default=150.0, metadata=_POS)
    kd_att: float = field(default=25.0, metadata=_POS)
    kp_yaw: float = field(default=16.0, metadata=_POS)
    kd_yaw: float = field(default=8.0, metadata=_POS)
    filter_hz: float = field(default=30.0, metadata={"allowed": (0.1, 1e4)})
    max_tilt: float = field(default=0.35, metadata={"allowed": (0.0, 1.5)})
    yaw_lead_s: float = field(default=0.02, metadata={"allowed": (0.0, 1.0)})
    esc_rate_hz: float = field(default=250.0, metadata={"allowed": (1.0, 1e4)})
    esc_threshold_w2: float = field(default=20.0, metadata=_POS)
    thrust_reserve_w2: float = field(default=30.0, metadata=_POS)


(KP_XY, KD_XY, KP_Z, KD_Z, KP_ATT, KD_ATT, KP_YAW, KD_YAW, ALPHA, MAX_TILT, YAW_LEAD, ESC_THR, RESERVE,
 M, G, IX, IY, IZ, B, LB, D, W2MAX) = range(22)
# State: previous rates (3), filtered angular acceleration (3), filtered applied torque (3), motor caps (4),
# the last applied w^2 estimate (4), whether rates are known yet, detected motor (1-4, 0 none), detection time.
S_W, S_DW, S_TAU, S_CAP, S_APPL, S_INIT, S_MOTOR, S_DET_T = 0, 3, 6, 9, 13, 17, 18, 19
N_STATE = 20


def pack(g: IndiGains, ctx: LawContext) -> np.ndarray:
    af = ctx.airframe
    alpha = 1.0 - math.exp(-2.0 * math.pi * g.filter_hz * ctx.dt)  # first-order low-pass over one period
    return np.array([g.kp_xy, g.kd_xy, g.kp_z, g.kd_z, g.kp_att, g.kd_att, g.kp_yaw, g.kd_yaw, alpha, g.max_tilt,
                     g.yaw_lead_s, g.esc_threshold_w2, g.thrust_reserve_w2, af.m, af.g, af.Ix, af.Iy, af.Iz, af.b,
                     af.l * af.b, af.d, af.w2_max])


@kernel
def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


@kernel
def step(t: float, x: np.ndarray, ref: np.ndarray, prm: np.ndarray, p: np.ndarray, dt: float, esc: np.ndarray,
         w2: np.ndarray, st: np.ndarray, u: np.ndarray, att: np.ndarray) -> None:
    phi, dphi, theta, dtheta, psi, dpsi = x[0], x[1], x[2], x[3], x[4], x[5]
    caps = st[S_CAP:S_CAP + 4]
    appl = st[S_APPL:S_APPL + 4]
    if st[S_INIT] == 0.0:
        for i in range(4):
            caps[i] = prm[W2MAX]
    # What the motors gave last period: the ESC's rpm when a sample came, else the commands within the caps.
    for i in range(4):
        if esc[4] != 0.0:
            a = w2_from_rpm(esc[i])
            if w2[i] - a > prm[ESC_THR]:  # capped: it gives less than it is told, so that is its limit
                caps[i] = a
                if st[S_MOTOR] == 0.0:
                    st[S_MOTOR] = i + 1
                    st[S_DET_T] = t
            appl[i] = a
        else:
            appl[i] = min(w2[i], caps[i])
    # Applied torques (Eq. 2) and measured angular accelerations, through the same low-pass filter.
    alpha = prm[ALPHA]
    tau = (prm[LB] * (appl[3] - appl[1]), prm[LB] * (appl[2] - appl[0]),
           prm[D] * (appl[0] - appl[1] + appl[2] - appl[3]))
    rates = (dphi, dtheta, dpsi)
    for j in range(3):
        dw = (rates[j] - st[S_W + j]) / dt if st[S_INIT] != 0.0 else 0.0
        st[S_DW + j] += alpha * (dw - st[S_DW + j])
        st[S_TAU + j] += alpha * (tau[j] - st[S_TAU + j])
        st[S_W + j] = rates[j]
    st[S_INIT] = 1.0

    # Position and height: desired accelerations, thrust.
    ax = ref[6] + prm[KP_XY] * (ref[0] - x[6]) + prm[KD_XY] * (ref[3] - x[7])
    ay = ref[7] + prm[KP_XY] * (ref[1] - x[8]) + prm[KD_XY] * (ref[4] - x[9])
    az = ref[8] + prm[KP_Z] * (ref[2] - x[10]) + prm[KD_Z] * (ref[5] - x[11])
    f = prm[M] * (prm[G] + az) / max(math.cos(phi) * math.cos(theta), 0.5)
    # Never more thrust than leaves roll and pitch balanced (w1 = w3, w2 = w4), less a reserve.
    f_bal = prm[B] * (2.0 * min(caps[0], caps[2]) + 2.0 * min(caps[1], caps[3]) - prm[RESERVE])
    f_hover = 1.01 * prm[M] * prm[G]
    if f_bal < f_hover:
        f_bal = f_hover
    f = min(max(f, 0.0), f_bal)
    # Tilt references at the measured (led) yaw, small angles (Eq. 4), and their motion while the vehicle spins.
    ux = min(max(ax / prm[G], -1.0), 1.0)
    uy = min(max(ay / prm[G], -1.0), 1.0)
    norm = math.sqrt(ux * ux + uy * uy)
    lim = math.sin(prm[MAX_TILT])
    if norm > lim:
        ux *= lim / norm
        uy *= lim / norm
    yaw = psi + dpsi * prm[YAW_LEAD]
    s, c = math.sin(yaw), math.cos(yaw)
    phi_d = math.asin(min(max(ux * s - uy * c, -1.0), 1.0))
    theta_d = math.asin(min(max(ux * c + uy * s, -1.0), 1.0))
    att[0] = phi_d
    att[1] = theta_d
    dphi_d, ddphi_d, dtheta_d, ddtheta_d = relaxed_reference_derivatives(ux, uy, yaw, dpsi, st[S_DW + 2])
    # Angular accelerations asked for, then the incremental inversion.
    nu_phi = prm[KP_ATT] * (phi_d - phi) + prm[KD_ATT] * (dphi_d - dphi) + ddphi_d
    nu_theta = prm[KP_ATT] * (theta_d - theta) + prm[KD_ATT] * (dtheta_d - dtheta) + ddtheta_d
    nu_psi = prm[KP_YAW] * _wrap(ref[9] - psi) - prm[KD_YAW] * dpsi
    v = np.empty(4)
    v[0] = f
    v[1] = st[S_TAU + 0] + prm[IX] * (nu_phi - st[S_DW + 0])
    v[2] = st[S_TAU + 1] + prm[IY] * (nu_theta - st[S_DW + 1])
    v[3] = st[S_TAU + 2] + prm[IZ] * (nu_psi - st[S_DW + 2])
    # Allocate within the caps: thrust, then roll/pitch, then yaw (yaw gives way first: the vehicle spins).
    c4 = caps.copy()
    allocate(v, c4, prm[B], prm[LB], prm[D], u)


def esc_period_us(g: IndiGains, control_period_us: int) -> int:
    """ESC telemetry every whole number of control periods nearest to the asked rate."""
    return max(1, round(1e6 / g.esc_rate_hz / control_period_us)) * control_period_us


def report(st: np.ndarray, g: IndiGains, ctx: LawContext) -> dict[str, object]:
    """The fault it found, in the form aftc reports it (so campaigns fill their detection columns), and its caps."""
    m = int(st[S_MOTOR])
    w2_max = ctx.airframe.w2_max
    det = {"motor": m, "time_s": float(st[S_DET_T]), "cap_w2": float(st[S_CAP + m - 1]),
           "gamma_estimate": float(1.0 - st[S_CAP + m - 1] / w2_max)} if m else None
    return {"detected": det, "mode": "reallocated" if m else "passive",
            "caps_w2": [float(v) for v in st[S_CAP:S_CAP + 4]]}


def status(st: np.ndarray) -> tuple[int, int]:
    return int(st[S_MOTOR]), 1 if st[S_MOTOR] else 0


LAW = Law(name="indi", gains=IndiGains, default_gains=Path(__file__).with_name("indi.yaml"), n_state=N_STATE,
          step=step, pack=pack, output="w2", esc_period_us=esc_period_us, report=report, status=status,
          summary="incremental NDI attitude loop with fault-aware allocation (examples/laws)")
