"""The verdict of a flight: crashed or completed, tracking errors, saturation — accumulated row by row.

One compiled accumulator serves every path: the in-process loop and the batched sweep update it as they fly,
and a flight through the stack replays its records through it, so all of them judge by the same rules.
Crash criteria (readings #14): the plant's physical ones (non-finite state, ground impact after take-off, tilt
beyond the limit) and the experiment's (position error beyond the limit). Loss of yaw control, |psi - psi_d|
beyond 180 degrees (psi unwrapped), is reported with its time but is not a crash.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadlaws.registry import display_name
from quadrotor.crash import CRASH_POSITION, CRASH_REASONS, physical_crash
from quadrotor.jit import borrowing_kernel, inline_kernel
from quadrotor.physics import TAKEOFF_HEIGHT_M

(A_ROWS, A_SUM_E2, A_MAX_E, A_MAX_TILT, A_FINAL_E, A_CRASH, A_CRASH_T, A_YAW_LOST_T, A_TAKEN_OFF, A_END_T) = range(10)
A_MOTOR_SAT = 10  # 4 counters: commanded w^2 at or beyond the motor's cap (fault included), or at zero
A_U_SAT = 14  # 4 counters: controller command outside the actuator position limits
N_ACC = 18


def new_accumulator() -> np.ndarray:
    acc = np.zeros(N_ACC)
    acc[A_YAW_LOST_T] = -1.0
    return acc


@borrowing_kernel
def _physical(acc: np.ndarray, t: float, x: np.ndarray, crit: np.ndarray) -> bool:
    """Take-off and the plant's own criteria for state ``x`` at ``t``; True when it is a crash."""
    if x[10] > TAKEOFF_HEIGHT_M:
        acc[A_TAKEN_OFF] = 1.0
    acc[A_END_T] = t
    code = physical_crash(x, acc[A_TAKEN_OFF], crit)
    if code != 0:
        acc[A_CRASH] = code
        acc[A_CRASH_T] = t
    return code != 0


@inline_kernel
def verdict_row(acc: np.ndarray, t: float, x: np.ndarray, ref: np.ndarray, u_cmd: np.ndarray, w2_cmd: np.ndarray,
                w2_cap: np.ndarray, lim: np.ndarray, crit: np.ndarray) -> None:
    """Account one flown control period: true state ``x`` at time ``t`` against the reference ``ref``."""
    if acc[A_CRASH] != 0.0 or _physical(acc, t, x, crit):
        return
    e = math.sqrt((x[6] - ref[0]) ** 2 + (x[8] - ref[1]) ** 2 + (x[10] - ref[2]) ** 2)
    acc[A_ROWS] += 1.0
    acc[A_SUM_E2] += e * e
    if e > acc[A_MAX_E]:
        acc[A_MAX_E] = e
    acc[A_FINAL_E] = e
    acc[A_END_T] = t
    tilt = max(abs(x[0]), abs(x[2]))
    if tilt > acc[A_MAX_TILT]:
        acc[A_MAX_TILT] = tilt
    if acc[A_YAW_LOST_T] < 0.0 and abs(x[4] - ref[9]) > math.pi:
        acc[A_YAW_LOST_T] = t
    for i in range(4):
        if w2_cmd[i] >= w2_cap[i] or w2_cmd[i] <= 0.0:
            acc[A_MOTOR_SAT + i] += 1.0
        if u_cmd[i] < lim[i] or u_cmd[i] > lim[4 + i] or not np.isfinite(u_cmd[i]):
            acc[A_U_SAT + i] += 1.0
    if e > crit[1]:
        acc[A_CRASH] = CRASH_POSITION
        acc[A_CRASH_T] = t


@borrowing_kernel
def verdict_end(acc: np.ndarray, t: float, x: np.ndarray, crit: np.ndarray) -> None:
    """Account the state at the end of the last period flown (a crash inside that period shows here)."""
    if acc[A_CRASH] == 0.0:
        _physical(acc, t, x, crit)


def verdict_fields(acc: np.ndarray, duration_s: float) -> dict[str, Any]:
    """The verdict part of summary.json from an accumulator."""
    rows = max(acc[A_ROWS], 1.0)
    crashed = acc[A_CRASH] != 0.0
    completed = (not crashed) and acc[A_END_T] >= duration_s - 1e-9
    return {
        "completed": bool(completed),
        "crash": {"time_s": float(acc[A_CRASH_T]), "reason": CRASH_REASONS[int(acc[A_CRASH])]} if crashed else None,
        "yaw_control_lost": {"time_s": float(acc[A_YAW_LOST_T])} if acc[A_YAW_LOST_T] >= 0 else None,
        "rms_position_error_m": float(math.sqrt(acc[A_SUM_E2] / rows)),
        "max_position_error_m": float(acc[A_MAX_E]),
        "max_tilt_deg": float(math.degrees(acc[A_MAX_TILT])),
        "final_position_error_m": float(acc[A_FINAL_E]),
        "motor_saturation_fraction": [float(acc[A_MOTOR_SAT + i] / rows) for i in range(4)],
        "actuator_saturation_fraction": dict(zip(("F", "tau_phi", "tau_theta", "tau_psi"),
                                                 (float(acc[A_U_SAT + i] / rows) for i in range(4)), strict=True)),
        "flown_s": float(acc[A_END_T]),
    }


def verdict_line(summary: dict[str, Any]) -> str:
    name = display_name(summary["controller"])
    fault = summary["fault"]
    what = (f"motor {fault['motor']} {fault['kind']} gamma={fault['gamma']:g} from t={fault['onset_s']:g} s"
            if fault["kind"] != "none" else "no fault")
    if summary["completed"]:
        head = (f"{name}: COMPLETED the mission ({what}); RMS error {summary['rms_position_error_m']:.3f} m, "
                f"max {summary['max_position_error_m']:.3f} m")
    else:
        crash = summary["crash"]
        if crash:
            head = f"{name}: CRASHED at t={crash['time_s']:.3f} s ({crash['reason']}; {what})"
        else:
            head = f"{name}: INCOMPLETE, flown {summary['flown_s']:.3f} of {summary['duration_s']:g} s ({what})"
    if summary.get("yaw_control_lost"):
        head += f"; yaw control lost at t={summary['yaw_control_lost']['time_s']:.3f} s"
    return head
