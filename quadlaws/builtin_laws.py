"""quadftc's own laws, registered through the same interface as a user's (:mod:`quadlaws.law`): the paper's
CISMC and PID cascades (Eqs. 4-8, Table 4) and AFTC (issue 8, :mod:`quadlaws.aftc`), which is CISMC until its
fault detection fires and then supplies its own allocation within the estimated motor limits.

Each cascade runs in PX4's order: position controllers -> Eq. (4) -> attitude controllers; the framework adds
the reference before and the saturation filter and mixer after. The parameter vector ``prm`` starts with the
cascade's options (OPT_*), then the law's gains; the state holds the integrators, the two clip counters and,
for aftc, the fault-detection block.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from quadlaws.aftc import (
    AP_ATT,
    AP_B,
    AP_D,
    AP_IX,
    AP_IZ,
    AP_LB,
    AP_TILT_FRAC,
    AP_TILT_MAX,
    AP_TILT_RATE_MIN,
    AP_TORQUE_FRAC,
    AP_YAW_LEAD,
    N_AP,
    N_ASTATE,
    S_ALLOC_FLAGS,
    S_CAPS,
    S_MODE,
    S_MOTOR,
    S_TPSI_ACH,
    AftcConfig,
    aftc_report,
    aftc_vector,
    balanced_thrust_max,
    load_aftc_config,
    motor_caps,
    relaxed_reference_derivatives,
)
from quadlaws.allocation import ALLOC_ROLL_PITCH, ALLOC_THRUST, ALLOC_YAW, allocate, symmetric_authority
from quadlaws.cascade import attitude_reference
from quadlaws.cascade_bumpless import cismc_bumpless, pid_bumpless
from quadlaws.cascade_layout import (
    COUNTERS,
    L_AFTC,
    L_CLIP_ASIN,
    L_CLIP_U1,
    L_INTEGRAL,
    L_SIGMA,
    N_CASCADE,
    N_OPT,
    OPT_COS_MIN,
    OPT_U1_MIN,
    OPT_YAW_MEASURED,
    OPT_Z_FF,
    PRM_AFT,
    PRM_GAINS,
)
from quadlaws.cismc import cismc_channel
from quadlaws.fdi import fdi_step
from quadlaws.gains import CHANNELS, CISMC_KEYS, PidGains, load_cismc_gains, load_pid_gains
from quadlaws.law import Law, LawContext
from quadlaws.pid import pid_channel
from quadrotor.frames import wrap_pi
from quadrotor.jit import inline_kernel
from quadrotor.model import (
    P_DRAG_ABS,
    P_G,
    P_H1,
    P_H3,
    P_H4,
    P_H6,
    P_H7,
    P_H8,
    P_H9,
    P_H10,
    P_H11,
    P_HB1,
    P_HB2,
    P_HB3,
    P_JR_IX,
    P_JR_IY,
    P_M,
    rotational_drag,
)
from quadrotor.resources import configs_dir


@dataclass(frozen=True)
class CismcGains:
    table: np.ndarray  # (6, 4): rows x, y, z, phi, theta, psi; columns k0, k1, K, mu

    def as_dict(self) -> dict[str, Any]:
        return {ch: dict(zip(CISMC_KEYS, map(float, self.table[i]), strict=True)) for i, ch in enumerate(CHANNELS)}


@dataclass(frozen=True)
class AftcGains:
    cismc: CismcGains  # the passive law (and the gains it keeps after a detection)
    config: AftcConfig

    def as_dict(self) -> dict[str, Any]:
        return {"cismc": self.cismc.as_dict(), "aftc": asdict(self.config)}


def options(ctx: LawContext, z_feedforward: bool = False) -> np.ndarray:
    cfg, af = ctx.config, ctx.airframe
    opts = np.zeros(N_OPT)
    opts[OPT_Z_FF] = 1.0 if z_feedforward else 0.0
    opts[OPT_U1_MIN] = cfg.u1_min_fraction * af.m * af.g
    opts[OPT_YAW_MEASURED] = 1.0 if cfg.yaw_for_inversion == "measured" else 0.0
    opts[OPT_COS_MIN] = cfg.cos_min
    return opts


@inline_kernel
def cismc_cascade(t: float, xm: np.ndarray, ref: np.ndarray, prm: np.ndarray, p: np.ndarray, dt: float,
                  esc: np.ndarray, w2: np.ndarray, st: np.ndarray, u_cmd: np.ndarray, att: np.ndarray,
                  with_aftc: bool) -> None:
    """The CISMC cascade; ``with_aftc``: with aftc's fault detection, reconfiguration and relaxed yaw."""
    cis = prm[PRM_GAINS:PRM_GAINS + 24]
    ast = st[L_AFTC:L_AFTC + N_ASTATE]
    aft = prm[PRM_AFT:PRM_AFT + N_AP]
    active = False
    relaxed = False
    if with_aftc:
        fdi_step(ast, xm, esc, w2, p, aft, dt, t)
        active = ast[S_MODE] != 0.0
        relaxed = ast[S_MODE] == 2.0
    phi, dphi, theta, dtheta, psi, dpsi = xm[0], xm[1], xm[2], xm[3], xm[4], xm[5]
    m = p[P_M]
    g = p[P_G]
    cos_tilt = math.cos(phi) * math.cos(theta)
    if cos_tilt < prm[OPT_COS_MIN]:
        cos_tilt = prm[OPT_COS_MIN]
    psi_ref = ref[9]
    yaw_inv = psi if prm[OPT_YAW_MEASURED] != 0.0 else psi_ref
    if active:
        # Reconfigured: the tilt must point where the vehicle actually is in yaw (readings #16), led by the filter lag.
        yaw_inv = psi + dpsi * aft[AP_YAW_LEAD]

    # Outer loop: z gives u1, then x and y give the virtual inputs u_x, u_y.
    u1, st[L_SIGMA + 2] = cismc_channel(xm[10] - ref[2], xm[11] - ref[5], p[P_H11] * xm[11] - g - ref[8],
                                        cos_tilt / m, st[L_SIGMA + 2], cis[8], cis[9], cis[10], cis[11], dt)
    if active:
        motor_caps(ast, aft, ast[S_CAPS:S_CAPS + 4])  # the limits as estimated
        # Thrust demand kept below what leaves roll and pitch balanced (quadlaws.aftc.balanced_thrust_max): the
        # allocation ranks thrust first, and a saturated thrust demand would otherwise spend the attitude authority.
        f_bal = balanced_thrust_max(ast[S_CAPS:S_CAPS + 4], aft)
        if u1 > f_bal:
            u1 = f_bal
    u1_div = u1
    if u1_div < prm[OPT_U1_MIN]:
        u1_div = prm[OPT_U1_MIN]
        st[L_CLIP_U1] += 1.0
    sigma_x_old = st[L_SIGMA + 0]
    sigma_y_old = st[L_SIGMA + 1]
    ux, st[L_SIGMA + 0] = cismc_channel(xm[6] - ref[0], xm[7] - ref[3], p[P_H9] * xm[7] - ref[6], u1_div / m,
                                        st[L_SIGMA + 0], cis[0], cis[1], cis[2], cis[3], dt)
    uy, st[L_SIGMA + 1] = cismc_channel(xm[8] - ref[1], xm[9] - ref[4], p[P_H10] * xm[9] - ref[7], u1_div / m,
                                        st[L_SIGMA + 1], cis[4], cis[5], cis[6], cis[7], dt)
    auth_p = 0.0
    auth_r = 0.0
    if relaxed:
        # What the (estimated) motor limits leave for roll and pitch at this thrust, and the tilt that needs.
        caps = ast[S_CAPS:S_CAPS + 4]
        auth_p, auth_r = symmetric_authority(caps, max(u1, 0.0) / aft[AP_B])
        tau_auth = aft[AP_LB] * min(auth_p, auth_r)
        tilt = aft[AP_TILT_MAX]
        spin2 = 2.0 * aft[AP_IX] * max(dpsi * dpsi, aft[AP_TILT_RATE_MIN] * aft[AP_TILT_RATE_MIN])
        if spin2 > 0.0 and aft[AP_TILT_FRAC] * tau_auth / spin2 < tilt:
            tilt = aft[AP_TILT_FRAC] * tau_auth / spin2
        norm = math.sqrt(ux * ux + uy * uy)
        lim_xy = math.sin(tilt)
        if norm > lim_xy:
            ux *= lim_xy / norm
            uy *= lim_xy / norm
            # Anti-windup: the conditional integrators of x and y hold while the tilt is limited.
            st[L_SIGMA + 0] = sigma_x_old
            st[L_SIGMA + 1] = sigma_y_old
    phi_d, theta_d, clips = attitude_reference(ux, uy, yaw_inv)
    st[L_CLIP_ASIN] += clips
    att[0] = phi_d
    att[1] = theta_d

    # Inner loop: attitude.
    omega_r = (math.sqrt(max(w2[0], 0.0)) - math.sqrt(max(w2[1], 0.0)) + math.sqrt(max(w2[2], 0.0))
               - math.sqrt(max(w2[3], 0.0)))
    drag_abs = p[P_DRAG_ABS]
    e_psi = wrap_pi(psi - psi_ref)  # readings #17: the yaw error is wrapped
    f_phi = p[P_H1] * dtheta * dpsi - p[P_JR_IX] * omega_r * dtheta + p[P_H3] * rotational_drag(dphi, drag_abs)
    f_theta = p[P_H4] * dphi * dpsi + p[P_JR_IY] * omega_r * dphi + p[P_H6] * rotational_drag(dtheta, drag_abs)
    f_psi = p[P_H7] * dphi * dtheta + p[P_H8] * rotational_drag(dpsi, drag_abs)
    if relaxed:
        # Track the rotating references with their derivatives; yaw is given up.
        ddpsi = f_psi + ast[S_TPSI_ACH] / aft[AP_IZ]
        dphi_d, ddphi_d, dtheta_d, ddtheta_d = relaxed_reference_derivatives(ux, uy, yaw_inv, dpsi, ddpsi)
        g_ = aft[AP_ATT:AP_ATT + 8]
        tphi, st[L_SIGMA + 3] = cismc_channel(phi - phi_d, dphi - dphi_d, f_phi - ddphi_d, p[P_HB1],
                                              st[L_SIGMA + 3], g_[0], g_[1], g_[2], g_[3], dt)
        ttheta, st[L_SIGMA + 4] = cismc_channel(theta - theta_d, dtheta - dtheta_d, f_theta - ddtheta_d,
                                                p[P_HB2], st[L_SIGMA + 4], g_[4], g_[5], g_[6], g_[7], dt)
        tmax_r = aft[AP_TORQUE_FRAC] * aft[AP_LB] * auth_r
        tmax_p = aft[AP_TORQUE_FRAC] * aft[AP_LB] * auth_p
        tphi = -tmax_r if tphi < -tmax_r else (tmax_r if tphi > tmax_r else tphi)
        ttheta = -tmax_p if ttheta < -tmax_p else (tmax_p if ttheta > tmax_p else ttheta)
        tpsi = 0.0
    else:
        tphi, st[L_SIGMA + 3] = cismc_channel(phi - phi_d, dphi, f_phi, p[P_HB1], st[L_SIGMA + 3], cis[12],
                                              cis[13], cis[14], cis[15], dt)
        ttheta, st[L_SIGMA + 4] = cismc_channel(theta - theta_d, dtheta, f_theta, p[P_HB2], st[L_SIGMA + 4],
                                                cis[16], cis[17], cis[18], cis[19], dt)
        tpsi, st[L_SIGMA + 5] = cismc_channel(e_psi, dpsi, f_psi, p[P_HB3], st[L_SIGMA + 5], cis[20], cis[21],
                                              cis[22], cis[23], dt)
    u_cmd[0] = u1
    u_cmd[1] = tphi
    u_cmd[2] = ttheta
    u_cmd[3] = tpsi


@inline_kernel
def cismc_step(t: float, xm: np.ndarray, ref: np.ndarray, prm: np.ndarray, p: np.ndarray, dt: float,
               esc: np.ndarray, w2: np.ndarray, st: np.ndarray, u_cmd: np.ndarray, att: np.ndarray) -> None:
    cismc_cascade(t, xm, ref, prm, p, dt, esc, w2, st, u_cmd, att, False)


@inline_kernel
def aftc_step(t: float, xm: np.ndarray, ref: np.ndarray, prm: np.ndarray, p: np.ndarray, dt: float,
              esc: np.ndarray, w2: np.ndarray, st: np.ndarray, u_cmd: np.ndarray, att: np.ndarray) -> None:
    cismc_cascade(t, xm, ref, prm, p, dt, esc, w2, st, u_cmd, att, True)


@inline_kernel
def aftc_allocate(u_sat: np.ndarray, prm: np.ndarray, st: np.ndarray, w2_out: np.ndarray) -> bool:
    """Reconfigured output stage: constrained allocation within the estimated limits, never outside them."""
    ast = st[L_AFTC:L_AFTC + N_ASTATE]
    if ast[S_MODE] == 0.0:
        return False
    aft = prm[PRM_AFT:PRM_AFT + N_AP]
    caps = ast[S_CAPS:S_CAPS + 4]
    flags = allocate(u_sat, caps, aft[AP_B], aft[AP_LB], aft[AP_D], w2_out)
    if flags & ALLOC_THRUST:
        ast[S_ALLOC_FLAGS] += 1.0
    if flags & ALLOC_ROLL_PITCH:
        ast[S_ALLOC_FLAGS + 1] += 1.0
    if flags & ALLOC_YAW:
        ast[S_ALLOC_FLAGS + 2] += 1.0
    ast[S_TPSI_ACH] = aft[AP_D] * (w2_out[0] - w2_out[1] + w2_out[2] - w2_out[3])
    return True


@inline_kernel
def pid_step(t: float, xm: np.ndarray, ref: np.ndarray, prm: np.ndarray, p: np.ndarray, dt: float,
             esc: np.ndarray, w2: np.ndarray, st: np.ndarray, u_cmd: np.ndarray, att: np.ndarray) -> None:
    """The PID cascade of Eq. (8)."""
    pidg = prm[PRM_GAINS:PRM_GAINS + 18]
    phi, dphi, theta, dtheta, psi, dpsi = xm[0], xm[1], xm[2], xm[3], xm[4], xm[5]
    m = p[P_M]
    g = p[P_G]
    psi_ref = ref[9]
    yaw_inv = psi if prm[OPT_YAW_MEASURED] != 0.0 else psi_ref
    u1, st[L_INTEGRAL + 2] = pid_channel(ref[2] - xm[10], ref[5] - xm[11], st[L_INTEGRAL + 2], pidg[6], pidg[7],
                                         pidg[8], dt)
    if prm[OPT_Z_FF] != 0.0:
        u1 += m * g
    if u1 < prm[OPT_U1_MIN]:
        st[L_CLIP_U1] += 1.0  # counted as the CISMC cascade does (there x and y divide by u1)
    ax, st[L_INTEGRAL + 0] = pid_channel(ref[0] - xm[6], ref[3] - xm[7], st[L_INTEGRAL + 0], pidg[0], pidg[1],
                                         pidg[2], dt)
    ay, st[L_INTEGRAL + 1] = pid_channel(ref[1] - xm[8], ref[4] - xm[9], st[L_INTEGRAL + 1], pidg[3], pidg[4],
                                         pidg[5], dt)
    ux = ax / g  # readings #8: the x/y PID gives a desired acceleration
    uy = ay / g
    phi_d, theta_d, clips = attitude_reference(ux, uy, yaw_inv)
    st[L_CLIP_ASIN] += clips
    att[0] = phi_d
    att[1] = theta_d
    e_psi = wrap_pi(psi - psi_ref)  # readings #17: the yaw error is wrapped
    tphi, st[L_INTEGRAL + 3] = pid_channel(phi_d - phi, -dphi, st[L_INTEGRAL + 3], pidg[9], pidg[10], pidg[11], dt)
    ttheta, st[L_INTEGRAL + 4] = pid_channel(theta_d - theta, -dtheta, st[L_INTEGRAL + 4], pidg[12], pidg[13],
                                             pidg[14], dt)
    tpsi, st[L_INTEGRAL + 5] = pid_channel(-e_psi, -dpsi, st[L_INTEGRAL + 5], pidg[15], pidg[16], pidg[17], dt)
    u_cmd[0] = u1
    u_cmd[1] = tphi
    u_cmd[2] = ttheta
    u_cmd[3] = tpsi


# ------------------------------------------------------------------------------------------------ gains


def _cismc_path(path: str | None, ctx: LawContext) -> str | None:
    return path or ctx.config.cismc_gains


def load_cismc(path: str | None, ctx: LawContext) -> CismcGains:
    return CismcGains(load_cismc_gains(_cismc_path(path, ctx)))


def load_pid(path: str | None, ctx: LawContext) -> PidGains:
    return load_pid_gains(ctx.config.pid_preset, path or ctx.config.pid_gains)


def load_aftc(path: str | None, ctx: LawContext) -> AftcGains:
    return AftcGains(CismcGains(load_cismc_gains(ctx.config.cismc_gains)), load_aftc_config(path or ctx.config.aftc))


def pack_cismc(g: CismcGains, ctx: LawContext) -> np.ndarray:
    return np.concatenate([options(ctx), g.table.ravel()])


def pack_pid(g: PidGains, ctx: LawContext) -> np.ndarray:
    return np.concatenate([options(ctx, g.z_feedforward), g.gains.ravel()])


def pack_aftc(g: AftcGains, ctx: LawContext) -> np.ndarray:
    return np.concatenate([options(ctx), g.cismc.table.ravel(),
                           aftc_vector(g.config, ctx.airframe, round(ctx.dt * 1e6))])


def aftc_esc_period(g: AftcGains, control_period_us: int) -> int:
    return g.config.esc_period_us(control_period_us)


def aftc_law_report(st: np.ndarray, g: AftcGains, ctx: LawContext) -> dict[str, Any]:
    return aftc_report(st[L_AFTC:L_AFTC + N_ASTATE], ctx.airframe.w2_max, g.config.source)


def aftc_status(st: np.ndarray) -> tuple[int, int]:
    return int(st[L_AFTC + S_MOTOR]), int(st[L_AFTC + S_MODE])


_CONTROLLERS = configs_dir() / "controllers"
CISMC = Law(name="cismc", gains=CismcGains, n_state=N_CASCADE, step=cismc_step, pack=pack_cismc,
            load_gains=load_cismc, default_gains=_CONTROLLERS / "cismc.yaml",
            gains_doc="x, y, z, phi, theta, psi: {k0, k1, K, mu} each (Table 4; k0, k1, mu > 0)",
            bumpless=cismc_bumpless, counters=COUNTERS,
            summary="the paper's conditional-integrator sliding-mode cascade (Eqs. 4-7, Table 4)")
PID = Law(name="pid", gains=PidGains, n_state=N_CASCADE, step=pid_step, pack=pack_pid, load_gains=load_pid,
          default_gains=_CONTROLLERS / "pid.yaml",
          gains_doc="table4: {x, y, z, phi, psi: [kP, kI, kD]}; presets: {NAME: {angle_scale, theta, z_feedforward}} "
                    "(--pid-preset picks one)",
          bumpless=pid_bumpless, counters=COUNTERS,
          summary="the paper's PID cascade (Eq. 8, Table 4 under the --pid-preset reading)")
AFTC = Law(name="aftc", gains=AftcGains, n_state=N_CASCADE + N_ASTATE, step=aftc_step, pack=pack_aftc,
           load_gains=load_aftc, default_gains=_CONTROLLERS / "aftc.yaml",
           gains_doc="fdi: {source, thresholds, debounce}; reconfiguration: {margins, tilt}; attitude: {phi, theta: "
                     "{k0, k1, K, mu}} (docs/aftc.md); the passive CISMC gains from cismc.yaml",
           allocate=aftc_allocate, bumpless=cismc_bumpless, esc_period_us=aftc_esc_period,
           report=aftc_law_report, status=aftc_status, counters=COUNTERS,
           summary="CISMC with fault detection, constrained allocation and relaxed yaw (docs/aftc.md)")
