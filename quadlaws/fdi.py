"""Fault detection and isolation in the companion, from what it can observe (never from the injected fault).

Two detectors run side by side; ``fdi.source`` in aftc.yaml picks the one the reconfiguration acts on:
- ``esc``: the applied speeds the ESCs report (``ESC_TELEMETRY_1_TO_4`` rpm, decoded by :mod:`quadrotor.esc`).
  A motor whose applied w^2 stays below the w^2 the companion commanded (the sample answers the last command) by
  more than a threshold for a debounce time is faulty; its cap is the applied value while it is saturated, and is
  lowered again whenever the motor is later seen saturated below the estimate.
- ``residual``: the torques that explain the observed angular accelerations (finite differences of the measured
  Euler rates, less the model's known drift, Eq. 3) against those the last command should give (Eq. 2), low-pass
  filtered and projected on each motor's column of Eq. (2): a single limited motor shows as a deficit on its own
  column, which must explain most of the residual. Thresholded and debounced; the cap is the mean applied w^2
  (command + raw deviation) while the deficit lasts.
The residual detector is armed once the vehicle is airborne (the ground holds it before take-off, which no
model predicts); the ESC detector needs no arming.
"""

from __future__ import annotations

import math

import numpy as np

from quadlaws.aftc import (
    AP_ARM_Z,
    AP_D,
    AP_ESC_DEB,
    AP_ESC_PERIOD,
    AP_ESC_THR,
    AP_HOVER_W2,
    AP_IX,
    AP_IY,
    AP_IZ,
    AP_LB,
    AP_RES_DEB,
    AP_RES_TAU,
    AP_RES_THR,
    AP_SOURCE,
    AP_YAW_MARGIN,
    S_ARMED,
    S_CAP,
    S_DET_T,
    S_ESC_CAP,
    S_ESC_DET_T,
    S_ESC_MOTOR,
    S_ESC_RUN,
    S_MODE,
    S_MODE_T,
    S_MOTOR,
    S_RES_APPL,
    S_RES_CAP,
    S_RES_DET_T,
    S_RES_FILT,
    S_RES_FPREV,
    S_RES_MOTOR,
    S_RES_PREV,
    S_RES_RUN,
    S_RES_VALID,
)
from quadrotor.esc import w2_from_rpm
from quadrotor.jit import borrowing_kernel
from quadrotor.model import (
    P_DRAG_ABS,
    P_G,
    P_H1,
    P_H3,
    P_H4,
    P_H6,
    P_H7,
    P_H8,
    P_H11,
    P_JR_IX,
    P_JR_IY,
    rotational_drag,
)


@borrowing_kernel
def fdi_esc(ast: np.ndarray, esc: np.ndarray, w2_prev: np.ndarray, aft: np.ndarray, t: float) -> None:
    """One ESC sample ``esc`` = [rpm1..4, fresh] against the command ``w2_prev`` it answers."""
    if esc[4] == 0.0:  # (the ESCs tell the truth on the ground too: no arming needed)
        return
    period = aft[AP_ESC_PERIOD] * 1e-6
    best = -1
    best_def = 0.0
    for i in range(4):
        applied = w2_from_rpm(esc[i])
        deficit = w2_prev[i] - applied
        if deficit > aft[AP_ESC_THR]:
            ast[S_ESC_RUN + i] += period
            if ast[S_ESC_RUN + i] >= aft[AP_ESC_DEB] + period - 1e-9 and deficit > best_def:
                best = i
                best_def = deficit
        else:
            ast[S_ESC_RUN + i] = 0.0
    if best < 0:
        return
    applied = w2_from_rpm(esc[best])
    if ast[S_ESC_MOTOR] == 0.0:
        ast[S_ESC_MOTOR] = best + 1
        ast[S_ESC_DET_T] = t
        ast[S_ESC_CAP] = applied
    elif ast[S_ESC_MOTOR] == best + 1 and applied < ast[S_ESC_CAP]:
        ast[S_ESC_CAP] = applied


@borrowing_kernel
def _drift(xm: np.ndarray, omega_r: float, p: np.ndarray, out: np.ndarray) -> None:
    """The known part of Eq. (3)'s angular and vertical accelerations (no input), and cos(phi) cos(theta)."""
    dphi, dtheta, dpsi = xm[1], xm[3], xm[5]
    da = p[P_DRAG_ABS]
    out[0] = p[P_H1] * dtheta * dpsi - p[P_JR_IX] * omega_r * dtheta + p[P_H3] * rotational_drag(dphi, da)
    out[1] = p[P_H4] * dphi * dpsi + p[P_JR_IY] * omega_r * dphi + p[P_H6] * rotational_drag(dtheta, da)
    out[2] = p[P_H7] * dphi * dtheta + p[P_H8] * rotational_drag(dpsi, da)
    out[3] = p[P_H11] * xm[11] - p[P_G]
    out[4] = math.cos(xm[0]) * math.cos(xm[2])


@borrowing_kernel
def fdi_residual(ast: np.ndarray, xm: np.ndarray, w2_prev: np.ndarray, p: np.ndarray, aft: np.ndarray,
                 dt: float, t: float) -> None:
    """One control period of the acceleration-residual detector (``w2_prev``: the command of the last period)."""
    omega_r = (math.sqrt(max(w2_prev[0], 0.0)) - math.sqrt(max(w2_prev[1], 0.0))
               + math.sqrt(max(w2_prev[2], 0.0)) - math.sqrt(max(w2_prev[3], 0.0)))
    f0 = ast[S_RES_FPREV + 0]
    f1 = ast[S_RES_FPREV + 1]
    f2 = ast[S_RES_FPREV + 2]
    fnow = ast[S_RES_FPREV:S_RES_FPREV + 5]
    _drift(xm, omega_r, p, fnow)
    rates = (xm[1], xm[3], xm[5], xm[11])
    valid = ast[S_RES_VALID] != 0.0 and ast[S_ARMED] != 0.0
    if valid:
        lb, d = aft[AP_LB], aft[AP_D]
        acc_phi = (rates[0] - ast[S_RES_PREV + 0]) / dt
        acc_theta = (rates[1] - ast[S_RES_PREV + 1]) / dt
        acc_psi = (rates[2] - ast[S_RES_PREV + 2]) / dt
        # Observed torques minus those Eq. (2) gives for the last command. Thrust is left out: differencing the
        # vertical speed is too coarse with some state sources (HIL_STATE_QUATERNION: 1 cm/s, i.e. 2.5 m/s^2 at
        # 250 Hz), while the rates are float32.
        w1, w2, w3, w4 = w2_prev[0], w2_prev[1], w2_prev[2], w2_prev[3]
        dtp = aft[AP_IX] * (acc_phi - 0.5 * (f0 + fnow[0])) - lb * (w4 - w2)
        dtt = aft[AP_IY] * (acc_theta - 0.5 * (f1 + fnow[1])) - lb * (w3 - w1)
        dty = aft[AP_IZ] * (acc_psi - 0.5 * (f2 + fnow[2])) - d * (w1 - w2 + w3 - w4)
        alpha = 1.0 - math.exp(-dt / aft[AP_RES_TAU])
        ast[S_RES_FILT + 0] += alpha * (dtp - ast[S_RES_FILT + 0])
        ast[S_RES_FILT + 1] += alpha * (dtt - ast[S_RES_FILT + 1])
        ast[S_RES_FILT + 2] += alpha * (dty - ast[S_RES_FILT + 2])
        fp, ft, fy = ast[S_RES_FILT + 0], ast[S_RES_FILT + 1], ast[S_RES_FILT + 2]
        norm2 = fp * fp + ft * ft + fy * fy
        # One motor i off by dev_i (applied - commanded w^2) gives dtau = dev_i * (its column of Eq. 2's torque rows):
        # columns (0, -lb, d), (-lb, 0, -d), (0, lb, d), (lb, 0, -d), all of squared length lb^2 + d^2.
        q = 1.0 / (lb * lb + d * d)
        best = -1
        best_def = 0.0
        for i in range(4):
            cp = 0.0 if i % 2 == 0 else (-lb if i == 1 else lb)
            ct = (-lb if i == 0 else lb) if i % 2 == 0 else 0.0
            cy = d if i % 2 == 0 else -d
            dev = q * (cp * fp + ct * ft + cy * fy)
            dev_raw = q * (cp * dtp + ct * dtt + cy * dty)
            deficit = -dev
            # The single-motor hypothesis must explain the residual (what it leaves is under half of it).
            rp, rt, ry = fp - dev * cp, ft - dev * ct, fy - dev * cy
            fits = rp * rp + rt * rt + ry * ry <= 0.25 * norm2
            if deficit > aft[AP_RES_THR] and fits:
                # The cap is the mean applied w^2 (command + raw deviation) over the run of the deficit.
                ast[S_RES_RUN + i] += dt
                ast[S_RES_APPL + i] += w2_prev[i] + dev_raw
                if ast[S_RES_RUN + i] >= aft[AP_RES_DEB] - 1e-9 and deficit > best_def:
                    best = i
                    best_def = deficit
            else:
                ast[S_RES_RUN + i] = 0.0
                ast[S_RES_APPL + i] = 0.0
        if best >= 0:
            cap = ast[S_RES_APPL + best] / max(round(ast[S_RES_RUN + best] / dt), 1.0)
            if cap < 0.0:
                cap = 0.0
            if ast[S_RES_MOTOR] == 0.0:
                ast[S_RES_MOTOR] = best + 1
                ast[S_RES_DET_T] = t
                ast[S_RES_CAP] = cap
            elif ast[S_RES_MOTOR] == best + 1 and cap < ast[S_RES_CAP]:
                ast[S_RES_CAP] = cap
    for j in range(4):
        ast[S_RES_PREV + j] = rates[j]
    ast[S_RES_VALID] = 1.0


@borrowing_kernel
def fdi_step(ast: np.ndarray, xm: np.ndarray, esc: np.ndarray, w2_prev: np.ndarray, p: np.ndarray,
             aft: np.ndarray, dt: float, t: float) -> None:
    """Run both detectors, then let the configured one set the fault estimate and the mode."""
    if ast[S_ARMED] == 0.0 and xm[10] > aft[AP_ARM_Z]:
        ast[S_ARMED] = 1.0
    fdi_esc(ast, esc, w2_prev, aft, t)
    fdi_residual(ast, xm, w2_prev, p, aft, dt, t)
    if aft[AP_SOURCE] == 0.0:
        motor, cap, det_t = ast[S_ESC_MOTOR], ast[S_ESC_CAP], ast[S_ESC_DET_T]
    else:
        motor, cap, det_t = ast[S_RES_MOTOR], ast[S_RES_CAP], ast[S_RES_DET_T]
    if motor == 0.0:
        return
    if ast[S_MOTOR] == 0.0:
        ast[S_DET_T] = det_t
    ast[S_MOTOR] = motor
    ast[S_CAP] = cap
    mode = 2.0 if cap < (1.0 + aft[AP_YAW_MARGIN]) * aft[AP_HOVER_W2] else 1.0
    if mode != ast[S_MODE]:
        ast[S_MODE] = mode
        ast[S_MODE_T] = t
