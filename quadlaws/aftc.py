"""The active fault-tolerant controller (docs/aftc.md): CISMC until a motor fault is detected, then constrained
allocation within the estimated motor limits and, when those make yaw infeasible, relaxed yaw.

Modes (state slot S_MODE): 0 passive (exactly CISMC, Table 4), 1 reallocated with yaw held, 2 relaxed yaw: the
yaw demand is dropped (the vehicle spins, Mueller & D'Andrea's relaxed hover), Eq. (4) is inverted with the
measured (led) yaw and the attitude loops track the rotating references with their derivatives. The controller
is never told the fault: it decides from :mod:`quadlaws.fdi`. Parameters: ``configs/controllers/aftc.yaml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadrotor.airframe import Airframe
from quadrotor.config_file import read_mapping
from quadrotor.jit import borrowing_kernel
from quadrotor.resources import configs_dir

FDI_SOURCES = ("esc", "residual")
MODES = ("passive", "reallocated", "relaxed-yaw")

# Parameter vector layout.
(AP_SOURCE, AP_ARM_Z, AP_ESC_PERIOD, AP_ESC_THR, AP_ESC_DEB, AP_RES_THR, AP_RES_DEB, AP_RES_TAU, AP_CAP_MARGIN,
 AP_YAW_MARGIN, AP_YAW_LEAD, AP_B, AP_LB, AP_D, AP_W2MAX, AP_HOVER_W2, AP_IX, AP_IY, AP_IZ) = range(19)
AP_ATT = 19  # 8: phi k0, k1, K, mu, theta k0, k1, K, mu
AP_TILT_MAX, AP_TILT_FRAC, AP_TORQUE_FRAC, AP_THRUST_RESERVE, AP_TILT_RATE_MIN = 27, 28, 29, 30, 31
N_AP = 32

# State block layout (inside the controller's state vector, from C_AFTC on).
S_MODE, S_ARMED, S_RES_VALID = 0, 1, 2
S_ESC_RUN = 3  # 4: how long each motor has been below its command (ESC)
S_ESC_DET_T, S_ESC_MOTOR, S_ESC_CAP = 7, 8, 9  # motor is 1-4, 0 = none
S_RES_PREV = 10  # 4: previous measured dphi, dtheta, dpsi, dz
S_RES_FPREV = 14  # 5: drift of the model at the previous state (phi, theta, psi, z accelerations), cos tilt
S_RES_FILT = 19  # 4: filtered per-motor w^2 deviation (applied - commanded)
S_RES_APPL = 23  # 4: sum of the applied w^2 estimates over the current deficit run
S_RES_RUN = 27  # 4
S_RES_DET_T, S_RES_MOTOR, S_RES_CAP = 31, 32, 33
S_DET_T, S_MOTOR, S_CAP, S_MODE_T = 34, 35, 36, 37
S_TPSI_ACH = 38  # yaw torque the allocation achieved last period (for the spin acceleration)
S_ALLOC_FLAGS = 39  # periods in which a priority level had to give way: 3 counters (thrust, roll/pitch, yaw)
S_CAPS = 42  # 4: the limits the allocation respected last period
N_ASTATE = 46


class AftcConfigError(ValueError):
    pass


@dataclass(frozen=True)
class AftcConfig:
    source: str = "esc"
    arm_height_m: float = 0.3
    esc_rate_hz: float = 250.0
    esc_threshold_w2: float = 20.0
    esc_debounce_s: float = 0.004
    residual_threshold_w2: float = 40.0
    residual_debounce_s: float = 0.004
    residual_tau_s: float = 0.004
    cap_margin_w2: float = 4.0
    yaw_margin: float = 0.1
    yaw_lead_s: float = 0.02
    max_tilt_rad: float = 0.35
    tilt_torque_fraction: float = 0.5
    torque_fraction: float = 0.95
    thrust_reserve_w2: float = 30.0
    tilt_rate_min: float = 5.0
    attitude: tuple[float, ...] = (1.0, 10.0, 30.0, 1.0, 1.0, 10.0, 30.0, 1.0)

    def __post_init__(self) -> None:
        if self.source not in FDI_SOURCES:
            raise AftcConfigError(f"aftc fdi.source {self.source!r} is not known; allowed: {', '.join(FDI_SOURCES)}")
        for key in ("arm_height_m", "esc_threshold_w2", "esc_debounce_s", "residual_threshold_w2",
                    "residual_debounce_s", "cap_margin_w2", "yaw_margin", "yaw_lead_s", "esc_rate_hz",
                    "max_tilt_rad", "tilt_torque_fraction", "torque_fraction", "thrust_reserve_w2",
                    "tilt_rate_min"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0.0):
                raise AftcConfigError(f"aftc {key} = {v!r} is out of range; allowed >= 0")
        if not (math.isfinite(self.residual_tau_s) and self.residual_tau_s > 0.0):
            raise AftcConfigError(f"aftc residual_tau_s = {self.residual_tau_s!r} is out of range; allowed > 0")
        if len(self.attitude) != 8 or any(v <= 0.0 for v in self.attitude):
            raise AftcConfigError("aftc attitude gains must be k0, k1, K, mu > 0 for phi and theta")

    def esc_period_us(self, control_period_us: int) -> int:
        """ESC sample period in whole control periods (0 = no ESC telemetry)."""
        if self.esc_rate_hz <= 0.0:
            return 0
        n = max(1, round(1e6 / self.esc_rate_hz / control_period_us))
        return n * control_period_us


def load_aftc_config(path: str | Path | None = None) -> AftcConfig:
    p = Path(path) if path else configs_dir() / "controllers" / "aftc.yaml"
    raw = read_mapping(p, "aftc", AftcConfigError)
    fdi = raw.get("fdi", {}) or {}
    rec = raw.get("reconfiguration", {}) or {}
    att = raw.get("attitude", {}) or {}
    known = {f for f in AftcConfig.__dataclass_fields__}
    flat: dict[str, object] = {}
    for section in (fdi, rec):
        for key, value in section.items():
            if key not in known:
                raise AftcConfigError(f"{p}: unknown key {key!r}; allowed: {', '.join(sorted(known - {'attitude'}))}")
            flat[key] = value if key == "source" else float(value)
    if att:
        gains = []
        for ch in ("phi", "theta"):
            row = att.get(ch)
            if not isinstance(row, dict) or any(k not in row for k in ("k0", "k1", "K", "mu")):
                raise AftcConfigError(f"{p}: attitude.{ch} needs k0, k1, K, mu")
            gains += [float(row["k0"]), float(row["k1"]), abs(float(row["K"])), float(row["mu"])]
        flat["attitude"] = tuple(gains)
    return AftcConfig(**flat)  # type: ignore[arg-type]


def aftc_vector(cfg: AftcConfig, af: Airframe, control_period_us: int) -> np.ndarray:
    v = np.zeros(N_AP)
    v[AP_SOURCE] = FDI_SOURCES.index(cfg.source)
    v[AP_ARM_Z] = cfg.arm_height_m
    v[AP_ESC_PERIOD] = cfg.esc_period_us(control_period_us)
    v[AP_ESC_THR] = cfg.esc_threshold_w2
    v[AP_ESC_DEB] = cfg.esc_debounce_s
    v[AP_RES_THR] = cfg.residual_threshold_w2
    v[AP_RES_DEB] = cfg.residual_debounce_s
    v[AP_RES_TAU] = cfg.residual_tau_s
    v[AP_CAP_MARGIN] = cfg.cap_margin_w2
    v[AP_YAW_MARGIN] = cfg.yaw_margin
    v[AP_YAW_LEAD] = cfg.yaw_lead_s
    v[AP_B] = af.b
    v[AP_LB] = af.l * af.b
    v[AP_D] = af.d
    v[AP_W2MAX] = af.w2_max
    v[AP_HOVER_W2] = af.hover_w2
    v[AP_IX], v[AP_IY], v[AP_IZ] = af.Ix, af.Iy, af.Iz
    v[AP_ATT:AP_ATT + 8] = cfg.attitude
    v[AP_TILT_MAX] = cfg.max_tilt_rad
    v[AP_TILT_FRAC] = cfg.tilt_torque_fraction
    v[AP_TORQUE_FRAC] = cfg.torque_fraction
    v[AP_THRUST_RESERVE] = cfg.thrust_reserve_w2
    v[AP_TILT_RATE_MIN] = cfg.tilt_rate_min
    return v


@borrowing_kernel
def motor_caps(ast: np.ndarray, aft: np.ndarray, caps: np.ndarray) -> None:
    """The limits the allocation respects: [w^2]max, the faulty motor's estimated cap less the margin.

    The margin is given at [w^2]max and scales with w = sqrt(w^2): the ESC's rpm quantisation is a fixed step in w,
    so its error in w^2 (2 w dw) shrinks with the speed (0.3 units at w^2 = 8 against 3 at 800)."""
    for i in range(4):
        caps[i] = aft[AP_W2MAX]
    m = int(ast[S_MOTOR])
    if m > 0:
        est = ast[S_CAP] if ast[S_CAP] > 0.0 else 0.0
        c = est - aft[AP_CAP_MARGIN] * math.sqrt(est / aft[AP_W2MAX])
        caps[m - 1] = c if c > 0.0 else 0.0


@borrowing_kernel
def relaxed_reference_derivatives(ux: float, uy: float, psi: float, dpsi: float,
                                  ddpsi: float) -> tuple[float, float, float, float]:
    """(dphi_d, ddphi_d, dtheta_d, ddtheta_d) of Eq. (4)'s references for a spinning vehicle, small-angle,
    with u_x, u_y held over the period: phi_d ~ a = u_x sin psi - u_y cos psi, theta_d ~ c = u_x cos psi + u_y sin psi,
    so a' = c psi', c' = -a psi'."""
    a = ux * math.sin(psi) - uy * math.cos(psi)
    c = ux * math.cos(psi) + uy * math.sin(psi)
    return c * dpsi, -a * dpsi * dpsi + c * ddpsi, -a * dpsi, -c * dpsi * dpsi - a * ddpsi


def aftc_report(ast: np.ndarray, w2_max: float, source: str) -> dict[str, object]:
    """The detections of both detectors, the estimate acted on and the mode reached, for summary.json."""

    def det(motor: float, t: float, cap: float) -> dict[str, float | int] | None:
        if motor == 0.0:
            return None
        return {"motor": int(motor), "time_s": float(t), "cap_w2": float(cap),
                "gamma_estimate": float(1.0 - cap / w2_max)}

    return {
        "fdi_source": source,
        "esc": det(ast[S_ESC_MOTOR], ast[S_ESC_DET_T], ast[S_ESC_CAP]),
        "residual": det(ast[S_RES_MOTOR], ast[S_RES_DET_T], ast[S_RES_CAP]),
        "detected": det(ast[S_MOTOR], ast[S_DET_T], ast[S_CAP]),
        "mode": MODES[int(ast[S_MODE])],
        "mode_since_s": float(ast[S_MODE_T]) if ast[S_MODE] != 0.0 else None,
        "allocation_gave_way_periods": {"thrust": int(ast[S_ALLOC_FLAGS]), "roll_pitch": int(ast[S_ALLOC_FLAGS + 1]),
                                        "yaw": int(ast[S_ALLOC_FLAGS + 2])},
    }


@borrowing_kernel
def balanced_thrust_max(caps: np.ndarray, aft: np.ndarray) -> float:
    """The largest thrust with roll and pitch balanced (w1 = w3, w2 = w4) less a reserve, so that the altitude
    loop can never use up the motors' roll/pitch authority (near a dead motor that would flip the vehicle)."""
    s_bal = 2.0 * min(caps[0], caps[2]) + 2.0 * min(caps[1], caps[3])
    s = s_bal - aft[AP_THRUST_RESERVE]
    # Never reserve so much that hover itself is cut off: keep at least 1 % over the hover thrust if it exists.
    s_hover = min(s_bal, 1.01 * 4.0 * aft[AP_HOVER_W2])
    if s < s_hover:
        s = s_hover
    return aft[AP_B] * (s if s > 0.0 else 0.0)


@dataclass(frozen=True)
class RelaxedHover:
    """Relaxed hover of Eq. (2) with motor 1 capped: w1^2 = w3^2 = c, w2^2 = w4^2 = w, F = m g (docs/aftc.md)."""

    gamma: float
    c: float
    w: float
    yaw_moment: float  # N m, 2 d (c - w)
    steady_spin: float | None  # rad/s: yaw rate where the rotational drag balances the moment (None: none exists)


def relaxed_hover(af: Airframe, gamma: float, cap: float | None = None) -> RelaxedHover:
    """The relaxed-hover point for a cap (1 - gamma) [w^2]max (or ``cap``) and its steady spin.

    The drag of Eq. (1) is -k_faz psi'^2 as printed (no sign: a negative spin is accelerated, no steady state for
    the negative moment a weak motor 1 gives) or -k_faz psi' |psi'| (``drag: abs``: r = -sqrt(|M| / k_faz))."""
    c = (1.0 - gamma) * af.w2_max if cap is None else cap
    w = af.m * af.g / (2.0 * af.b) - c
    moment = 2.0 * af.d * (c - w)
    spin: float | None
    if af.kfaz <= 0.0:
        spin = None
    elif af.drag == "abs":
        spin = math.copysign(math.sqrt(abs(moment) / af.kfaz), moment)
    else:
        spin = math.sqrt(moment / af.kfaz) if moment > 0 else None
    return RelaxedHover(gamma, c, w, moment, spin)
