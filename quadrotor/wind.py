"""Wind around the vehicle: a mean wind, a discrete gust and Dryden turbulence, as a velocity of the air.

Conventions. The model's world frame is ENU (x east, y north, z up). The mean wind is given as a speed and the
direction it blows *from*, in degrees clockwise from north (the meteorological and NED convention, as ArduPilot's
``SIM_WIND_DIR``): 0 = a north wind blowing towards the south, 90 = an east wind blowing west. The air then moves,
in ENU, with v_air = -speed (sin dir, cos dir, 0). The translational drag of Eq. (1) acts on the air-relative
velocity: m x'' = -k_x (x' - v_air_x) + ... (quadrotor.model).

Gust: the "1 - cosine" discrete gust (MIL-F-8785C, 3.7.2.4; the full 1 - cos form of certification practice),
v(t) = A/2 (1 - cos(2 pi (t - t0) / T)) for t0 <= t <= t0 + T, along the mean wind's direction.

Turbulence: the Dryden forms of MIL-F-8785C (3.7.2.3) at low altitude (h < 1000 ft), as MIL-HDBK-1797 repeats
them, with L_v = L_u (MIL-F-8785C's convention):

    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2          (h and L in ft)
    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    W20 (wind speed at 20 ft): light 15 kt, moderate 30 kt, severe 45 kt  (MIL-F-8785C Fig. 10)

    Phi_u(Omega) = sigma_u^2 (2 L_u / pi) / (1 + (L_u Omega)^2)
    Phi_v(Omega) = sigma_v^2 (L_v / pi) (1 + 3 (L_v Omega)^2) / (1 + (L_v Omega)^2)^2     (w likewise)

Taylor's frozen-turbulence hypothesis turns the spatial frequency Omega into time, omega = V Omega. A hovering
quadrotor does not fly through the air; the turbulence is carried past it by the wind, so V is the mean wind
speed when one is set, else the level's W20 (the wind that such turbulence comes with). The reference altitude h
is a parameter (default 20 ft, where W20 is defined), held fixed so that the filters are time-invariant. u lies
along the mean wind (north when there is none), v across it, w vertical.

Discretisation: each component is white noise through its Dryden shaping filter, H_u = sigma_u sqrt(2 T) /
(1 + T s) and H_v = sigma_v sqrt(T) (1 + sqrt(3) T s) / (1 + T s)^2 with T = L / V, advanced once per control
period by the exact discrete equivalent of the filter's state space (transition exp(A h) and the exact
integrated noise covariance), started from its stationary distribution. The sampled sequence therefore has the
Dryden autocorrelation exactly at the sample instants; its spectrum is the Dryden PSD up to aliasing, which is
negligible below a tenth of the sample rate (tests/test_world.py checks it with a Welch estimate). The white noise
is :mod:`quadrotor.prng`'s, counter = control step, so every path draws the same turbulence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadrotor.jit import borrowing_kernel, inline_kernel
from quadrotor.prng import normal_pair

FT = 0.3048  # m
KT = 0.514444  # m/s
TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")
W20_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}

# Layout of the wind parameter vector.
(WP_ON, WP_MEAN_E, WP_MEAN_N, WP_AX_E, WP_AX_N, WP_GUST_AMP, WP_GUST_T0_US, WP_GUST_DUR_US, WP_TURB,
 WP_U_PHI, WP_U_Q, WP_U_C, WP_U_P0,
 WP_V_PHI, WP_V_PHI21, WP_V_L11, WP_V_L21, WP_V_L22, WP_V_C1, WP_V_C2, WP_V_P11, WP_V_P21, WP_V_P22,
 WP_W_PHI, WP_W_PHI21, WP_W_L11, WP_W_L21, WP_W_L22, WP_W_C1, WP_W_C2, WP_W_P11, WP_W_P21, WP_W_P22) = range(33)
N_WIND = 33
# Wind state: the shaping filters' states (u: 1, v: 2, w: 2), then the last (u, v, w).
WS_U, WS_V1, WS_V2, WS_W1, WS_W2, WS_UVW = 0, 1, 2, 3, 4, 5
N_WIND_STATE = 8
# prng streams of normal pairs: three pairs a step for the five white inputs (u; v1, v2; w1, w2), three others for
# the stationary start.
STREAM_TURB = 1
STREAM_TURB_START = 4


class WindError(ValueError):
    pass


@dataclass(frozen=True)
class DrydenParameters:
    """Intensities (m/s) and scale lengths (m) of the three components at altitude ``h_m``."""

    sigma_u: float
    sigma_v: float
    sigma_w: float
    L_u: float
    L_v: float
    L_w: float
    w20: float


def dryden_parameters(level: str, altitude_m: float = 20 * FT) -> DrydenParameters:
    if level not in TURBULENCE_LEVELS:
        raise WindError(f"turbulence {level!r} is not known; allowed: {', '.join(TURBULENCE_LEVELS)}")
    h = max(altitude_m / FT, 10.0)  # the low-altitude forms start at 10 ft
    if h >= 1000.0:
        raise WindError(f"turbulence altitude {altitude_m!r} m is above the low-altitude forms; allowed < 304.8 m")
    w20 = W20_KT[level] * KT
    k = 0.177 + 0.000823 * h
    sigma_w = 0.1 * w20
    sigma_uv = sigma_w / k ** 0.4
    L_uv = h / k ** 1.2 * FT
    return DrydenParameters(sigma_uv, sigma_uv, sigma_w, L_uv, L_uv, h * FT, w20)


def dryden_psd(kind: str, sigma: float, L: float, V: float, f_hz: np.ndarray) -> np.ndarray:
    """The one-sided Dryden PSD in (m/s)^2 / Hz at frequencies ``f_hz`` (``kind`` "u" or "v"/"w")."""
    T = L / V
    x = (2.0 * math.pi * f_hz * T) ** 2
    if kind == "u":
        return 4.0 * T * sigma ** 2 / (1.0 + x)
    return 2.0 * T * sigma ** 2 * (1.0 + 3.0 * x) / (1.0 + x) ** 2


def _first_order(sigma: float, T: float, h: float) -> tuple[float, float, float, float]:
    """(phi, sqrt(Q), c, stationary sd) of x' = -x/T + n, y = c x, unit white n: var(y) = sigma^2."""
    a = 1.0 / T
    c = sigma * math.sqrt(2.0 * T) / T
    return math.exp(-a * h), math.sqrt((1.0 - math.exp(-2.0 * a * h)) / (2.0 * a)), c, math.sqrt(1.0 / (2.0 * a))


def _chol2(p11: float, p21: float, p22: float) -> tuple[float, float, float]:
    l11 = math.sqrt(p11)
    l21 = p21 / l11
    return l11, l21, math.sqrt(max(p22 - l21 * l21, 0.0))


def _second_order(sigma: float, T: float, h: float) -> tuple[float, ...]:
    """x1' = -a x1 + n, x2' = -a x2 + x1, y = c1 x1 + c2 x2 = sigma sqrt(T) (1 + sqrt(3) T s)/(1 + T s)^2 n.

    Returns (phi, phi21, L11, L21, L22, c1, c2, P11, P21, P22): transition [[phi, 0], [phi21, phi]], the Cholesky
    factor of the exact per-step noise covariance, the output weights and the stationary covariance's factor."""
    a = 1.0 / T
    K = sigma * math.sqrt(T)
    c1 = K * math.sqrt(3.0) / T
    c2 = K * (1.0 - math.sqrt(3.0)) / (T * T)
    e = math.exp(-a * h)
    e2 = e * e
    q11 = (1.0 - e2) / (2.0 * a)
    q21 = (1.0 - e2 * (1.0 + 2.0 * a * h)) / (4.0 * a * a)
    q22 = (2.0 - e2 * (2.0 + 4.0 * a * h + 4.0 * a * a * h * h)) / (8.0 * a ** 3)
    l11, l21, l22 = _chol2(q11, q21, q22)
    p11, p21, p22 = _chol2(1.0 / (2.0 * a), 1.0 / (4.0 * a * a), 1.0 / (4.0 * a ** 3))
    return e, h * e, l11, l21, l22, c1, c2, p11, p21, p22


@dataclass(frozen=True)
class Wind:
    speed: float = 0.0  # m/s, mean wind
    direction_deg: float = 0.0  # where it blows from, clockwise from north
    turbulence: str = "none"
    turbulence_altitude_m: float = 20 * FT
    gust_speed: float = 0.0  # m/s, amplitude of the 1 - cos gust
    gust_start_s: float = 10.0
    gust_duration_s: float = 2.0

    def __post_init__(self) -> None:
        for name, value, lo, hi in (("wind speed", self.speed, 0.0, 50.0),
                                    ("wind direction", self.direction_deg, -360.0, 360.0),
                                    ("gust speed", self.gust_speed, 0.0, 50.0),
                                    ("gust start", self.gust_start_s, 0.0, 1e6),
                                    ("gust duration", self.gust_duration_s, 1e-3, 1e4),
                                    ("turbulence altitude", self.turbulence_altitude_m, 0.0, 304.0)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
                raise WindError(f"{name} {value!r} is out of range; allowed [{lo:g}, {hi:g}]")
        dryden_parameters(self.turbulence, self.turbulence_altitude_m)

    @property
    def active(self) -> bool:
        return self.speed > 0.0 or self.gust_speed > 0.0 or self.turbulence != "none"

    @property
    def mean_enu(self) -> tuple[float, float]:
        d = math.radians(self.direction_deg)
        return -self.speed * math.sin(d), -self.speed * math.cos(d)

    @property
    def taylor_speed(self) -> float:
        return self.speed if self.speed > 0.0 else W20_KT[self.turbulence] * KT

    def vector(self, period_s: float) -> np.ndarray:
        v = np.zeros(N_WIND)
        if not self.active:
            return v
        v[WP_ON] = 1.0
        v[WP_MEAN_E], v[WP_MEAN_N] = self.mean_enu
        d = math.radians(self.direction_deg)
        v[WP_AX_E], v[WP_AX_N] = -math.sin(d), -math.cos(d)  # where the air goes: the u axis
        v[WP_GUST_AMP] = self.gust_speed
        v[WP_GUST_T0_US] = round(self.gust_start_s * 1e6)
        v[WP_GUST_DUR_US] = round(self.gust_duration_s * 1e6)
        if self.turbulence != "none":
            dp = dryden_parameters(self.turbulence, self.turbulence_altitude_m)
            V = self.taylor_speed
            v[WP_TURB] = 1.0
            v[WP_U_PHI:WP_U_P0 + 1] = _first_order(dp.sigma_u, dp.L_u / V, period_s)
            v[WP_V_PHI:WP_V_P22 + 1] = _second_order(dp.sigma_v, dp.L_v / V, period_s)
            v[WP_W_PHI:WP_W_P22 + 1] = _second_order(dp.sigma_w, dp.L_w / V, period_s)
        return v

    def as_dict(self) -> dict[str, object]:
        d: dict[str, object] = {"speed_m_s": self.speed, "from_deg": self.direction_deg,
                                "turbulence": self.turbulence}
        if self.turbulence != "none":
            dp = dryden_parameters(self.turbulence, self.turbulence_altitude_m)
            d["dryden"] = {"altitude_m": self.turbulence_altitude_m, "taylor_speed_m_s": self.taylor_speed,
                           "sigma_u_v_w_m_s": [dp.sigma_u, dp.sigma_v, dp.sigma_w],
                           "L_u_v_w_m": [dp.L_u, dp.L_v, dp.L_w], "model": "MIL-F-8785C low altitude"}
        if self.gust_speed > 0.0:
            d["gust"] = {"speed_m_s": self.gust_speed, "start_s": self.gust_start_s,
                         "duration_s": self.gust_duration_s, "shape": "1 - cos"}
        return d


@inline_kernel
def _second_order_step(wp: np.ndarray, at: int, ws: np.ndarray, j: int, n1: float, n2: float) -> float:
    x1 = ws[j]
    x2 = ws[j + 1]
    phi = wp[at]
    ws[j] = phi * x1 + wp[at + 2] * n1
    ws[j + 1] = wp[at + 1] * x1 + phi * x2 + wp[at + 3] * n1 + wp[at + 4] * n2
    return wp[at + 5] * ws[j] + wp[at + 6] * ws[j + 1]


@inline_kernel
def _second_order_start(wp: np.ndarray, at: int, ws: np.ndarray, j: int, n1: float, n2: float) -> float:
    ws[j] = wp[at + 7] * n1
    ws[j + 1] = wp[at + 8] * n1 + wp[at + 9] * n2
    return wp[at + 5] * ws[j] + wp[at + 6] * ws[j + 1]


@borrowing_kernel
def turbulence_step(wp: np.ndarray, seed: float, step: int, ws: np.ndarray, out: np.ndarray) -> None:
    """The turbulence components (u, v, w) of control step ``step`` into ``out``; call once per step, in order
    (step 0 draws the stationary start)."""
    first = STREAM_TURB_START if step == 0 else STREAM_TURB
    nu, nv1 = normal_pair(seed, first, step)
    nv2, nw1 = normal_pair(seed, first + 1, step)
    nw2, _ = normal_pair(seed, first + 2, step)
    if step == 0:
        ws[WS_U] = wp[WP_U_P0] * nu
        out[1] = _second_order_start(wp, WP_V_PHI, ws, WS_V1, nv1, nv2)
        out[2] = _second_order_start(wp, WP_W_PHI, ws, WS_W1, nw1, nw2)
    else:
        ws[WS_U] = wp[WP_U_PHI] * ws[WS_U] + wp[WP_U_Q] * nu
        out[1] = _second_order_step(wp, WP_V_PHI, ws, WS_V1, nv1, nv2)
        out[2] = _second_order_step(wp, WP_W_PHI, ws, WS_W1, nw1, nw2)
    out[0] = wp[WP_U_C] * ws[WS_U]


@borrowing_kernel
def wind_step(wp: np.ndarray, seed: float, step: int, t_us: float, ws: np.ndarray, out: np.ndarray) -> None:
    """The air's ENU velocity over control step ``step`` (starting at mission time ``t_us``) into ``out`` (3)."""
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    if wp[WP_ON] == 0.0:
        return
    ax_e = wp[WP_AX_E]
    ax_n = wp[WP_AX_N]
    along = 0.0
    dt = t_us - wp[WP_GUST_T0_US]
    if wp[WP_GUST_AMP] != 0.0 and 0.0 <= dt <= wp[WP_GUST_DUR_US]:
        along = 0.5 * wp[WP_GUST_AMP] * (1.0 - math.cos(2.0 * math.pi * dt / wp[WP_GUST_DUR_US]))
    out[0] = wp[WP_MEAN_E] + along * ax_e
    out[1] = wp[WP_MEAN_N] + along * ax_n
    if wp[WP_TURB] != 0.0:
        uvw = ws[WS_UVW:WS_UVW + 3]
        turbulence_step(wp, seed, step, ws, uvw)
        # u along the air's motion, v 90 degrees to its left (ENU), w up
        out[0] += uvw[0] * ax_e - uvw[1] * ax_n
        out[1] += uvw[0] * ax_n + uvw[1] * ax_e
        out[2] += uvw[2]
