"""One control period of N vehicles driven by external actions, in one compiled call: the learning environments'
step (quadftc.learn.fleet holds the arrays).

It is the batch loop of quadftc.lab.batch with the law's step replaced by the action: the same measurement
(quadrotor.estimate, quadrotor.wire), reference (quadlaws.reference), output stage (quadlaws.saturation, the
inverse mixer, quadlaws.law_kernels.finish_output), wire rounding, physics (quadrotor.physics.advance_world) and
verdict (quadftc.lab.verdict), in the same order, so that an episode whose actions are a policy's is that policy's
``simulate`` flight bit for bit. The observation and the action's meaning are quadlaws.policy's, the policy law's
own. Vehicles are spread over the cores (``prange``), each with its own time: an episode that ended is reset in the
next call (Gymnasium's next-step autoreset), while the others fly on.
"""

from __future__ import annotations

import numpy as np

from quadftc.lab.verdict import A_CRASH, A_YAW_LOST_T, N_ACC, verdict_end, verdict_row
from quadlaws.law_kernels import C_USAT, C_W2, N_OUT, O_REF, O_UCMD, O_W2, finish_output
from quadlaws.policy import H_ACTION, command, observe
from quadlaws.reference import N_REF, reference_at
from quadlaws.saturation import saturation_filter
from quadrotor.estimate import N_ESTIMATE, N_ESTIMATE_STATE, estimate_into
from quadrotor.jit import borrowing_kernel, inline_kernel, parallel_kernel, prange
from quadrotor.mixer import apply4
from quadrotor.model import N_STATE
from quadrotor.physics import S_CRASH, advance_world
from quadrotor.wire import measure_standard_into, motor_command_scaled_into
from quadrotor.world import N_WORLD_STATE, WS_EST, WV_EST, WV_SEED

# Reward terms (columns of ``terms``), each before its weight: the names RewardWeights gives them.
T_TRACKING, T_SURVIVAL, T_EFFORT, T_SMOOTHNESS, T_CRASH = range(5)
N_TERMS = 5
# Per-vehicle scratch row: the state before the period, the estimate, the measurement scratch, the motors.
X_ROW, X_EST, X_WIRE = 0, N_STATE, 2 * N_STATE
W_CMD, W_WIRE, W_APPLIED, W_CAP, W_TMP = 0, 4, 8, 12, 16
N_W = 20


@inline_kernel
def measure_and_observe(i: int, step: int, period_us: float, x: np.ndarray, wv: np.ndarray, wst: np.ndarray,
                        xs: np.ndarray, xm: np.ndarray, times: np.ndarray, points: np.ndarray, yaws: np.ndarray,
                        ref_mode: int, cst: np.ndarray, out: np.ndarray, iface: np.ndarray, obs: np.ndarray) -> None:
    """Vehicle i's measurement for control period ``step`` (which the estimate's state requires once a period, in
    order), the reference at its time (kept in ``out``, as the control period keeps it) and the observation."""
    wvi = wv[i]
    wsi = wst[i]
    xsi = xs[i]
    estimate_into(wvi[WV_EST:WV_EST + N_ESTIMATE], wvi[WV_SEED], step, x[i], wsi[WS_EST:WS_EST + N_ESTIMATE_STATE],
                  xsi[X_EST:X_EST + N_STATE])
    measure_standard_into(xsi[X_EST:X_EST + N_STATE], xsi[X_WIRE:X_WIRE + N_STATE], xm[i])
    ref = out[i, O_REF:O_REF + N_REF]
    reference_at((step * period_us) / 1e6, times, points, yaws, ref_mode, ref)
    observe(xm[i], ref, cst[i, C_W2:C_W2 + 4], iface, obs[i])


@borrowing_kernel
def fleet_range(lo, hi, resets_only, actions, pending, n_steps, period_us, n_sub, iface, mix, minv, w2_max, lim, crit,
                dt, times, points, yaws, ref_mode, weights, faults, worlds, plant_p, plant_mix, plant_w2, x, xm, xs,
                wmot, k, wst, status, cst, out, acc, steps, act_prev, obs, reward, terms, terminated, truncated):
    """One control period of every vehicle: a vehicle with ``pending`` set is reset instead (its state, world
    state, controller state and verdict back to the start; its scenario rows as the caller left them) and
    observed at t = 0, with reward 0 and neither flag set; every other one flies ``actions[i]`` (in [-1, 1]^4,
    quadlaws.policy.command) for one period, is judged by the verdict (``terminated``: a crash by its criteria;
    ``truncated``: the mission's end) and observed at the next period. ``pending`` comes back set for the
    vehicles that ended. With ``resets_only`` the pending vehicles are reset and the others left as they are (the
    same-step autoreset's second call). Vehicles ``lo`` to ``hi`` - 1, on one thread, without reference counting
    (as the batch's vehicle loop: quadrotor.jit.borrowing_kernel)."""
    mode = int(iface[H_ACTION])
    for i in range(lo, hi):
        if pending[i] != 0.0:
            for j in range(N_STATE):
                x[i, j] = 0.0
            for j in range(N_WORLD_STATE):
                wst[i, j] = 0.0
            for j in range(status.shape[1]):
                status[i, j] = 0.0
            for j in range(cst.shape[1]):
                cst[i, j] = 0.0
            for j in range(N_OUT):
                out[i, j] = 0.0
            for j in range(N_ACC):
                acc[i, j] = 0.0
            acc[i, A_YAW_LOST_T] = -1.0
            for j in range(4):
                act_prev[i, j] = 0.0
            for j in range(N_W):
                wmot[i, j] = 0.0
            steps[i] = 0
            pending[i] = 0.0
            reward[i] = 0.0
            for j in range(N_TERMS):
                terms[i, j] = 0.0
            terminated[i] = False
            truncated[i] = False
            measure_and_observe(i, 0, period_us, x, worlds, wst, xs, xm, times, points, yaws, ref_mode, cst, out,
                                iface, obs)
            continue
        if resets_only:
            continue
        step = steps[i]
        t = (step * period_us) / 1e6
        ci = cst[i]
        oi = out[i]
        wm = wmot[i]
        u_cmd = oi[O_UCMD:O_UCMD + 4]
        command(actions[i], iface, wm[W_TMP:W_TMP + 4], u_cmd)
        w2o = oi[O_W2:O_W2 + 4]
        if mode == 0:
            u_sat = ci[C_USAT:C_USAT + 4]
            saturation_filter(u_cmd, u_sat, lim, dt)
            apply4(minv, u_sat, w2o)
        else:  # the output stage of a law that gives w^2 (quadlaws.law_kernels.OUTPUT_W2)
            for j in range(4):
                w2o[j] = u_cmd[j]
            apply4(mix, w2o, u_cmd)
            for j in range(4):
                ci[C_USAT + j] = u_cmd[j]
        finish_output(ci, oi, w2_max)
        xsi = xs[i]
        for j in range(N_STATE):
            xsi[X_ROW + j] = x[i, j]
        for j in range(4):
            wm[W_CMD + j] = oi[O_W2 + j]
        motor_command_scaled_into(wm[W_CMD:W_CMD + 4], w2_max, plant_w2[i], wm[W_WIRE:W_WIRE + 4])
        advance_world(x[i], wm[W_WIRE:W_WIRE + 4], step * period_us, period_us, n_sub, plant_p[i], plant_mix[i],
                      plant_w2[i], faults[i], crit, status[i], wm[W_APPLIED:W_APPLIED + 4], wm[W_CAP:W_CAP + 4],
                      k[i], worlds[i], wst[i])
        verdict_row(acc[i], t, xsi[X_ROW:X_ROW + N_STATE], oi[O_REF:O_REF + N_REF], u_cmd, wm[W_CMD:W_CMD + 4],
                    wm[W_CAP:W_CAP + 4], lim, crit)
        steps[i] = step + 1
        crashed = acc[i, A_CRASH] != 0.0 or status[i, S_CRASH] != 0.0
        ended = steps[i] >= n_steps
        if crashed or ended:
            verdict_end(acc[i], (steps[i] * period_us) / 1e6, x[i], crit)
        # the judgement's own: a crash the end-of-mission check finds is a crash
        crashed = acc[i, A_CRASH] != 0.0 or status[i, S_CRASH] != 0.0
        measure_and_observe(i, step + 1, period_us, x, worlds, wst, xs, xm, times, points, yaws, ref_mode, cst, out,
                            iface, obs)
        ref = oi[O_REF:O_REF + N_REF]
        e2 = (x[i, 6] - ref[0]) ** 2 + (x[i, 8] - ref[1]) ** 2 + (x[i, 10] - ref[2]) ** 2
        e = np.sqrt(e2) if np.isfinite(e2) else 1e3
        effort = 0.0
        smooth = 0.0
        for j in range(4):
            v = wm[W_CMD + j] / w2_max
            effort += v * v
            a = actions[i, j]
            a = -1.0 if not (a >= -1.0) else (1.0 if a > 1.0 else a)
            d = a - act_prev[i, j]
            smooth += d * d
            act_prev[i, j] = a
        terms[i, T_TRACKING] = -e
        terms[i, T_SURVIVAL] = 0.0 if crashed else 1.0
        terms[i, T_EFFORT] = -0.25 * effort
        terms[i, T_SMOOTHNESS] = -0.25 * smooth
        terms[i, T_CRASH] = -1.0 if crashed else 0.0
        r = 0.0
        for j in range(N_TERMS):
            r += weights[j] * terms[i, j]
        reward[i] = r
        terminated[i] = crashed
        truncated[i] = ended and not crashed
        pending[i] = 1.0 if (crashed or ended) else 0.0


CHUNK = 16  # vehicles a thread takes at a time


@parallel_kernel
def fleet_step(resets_only, actions, pending, n_steps, period_us, n_sub, iface, mix, minv, w2_max, lim, crit, dt, times,
               points, yaws, ref_mode, weights, faults, worlds, plant_p, plant_mix, plant_w2, x, xm, xs, wmot, k, wst,
               status, cst, out, acc, steps, act_prev, obs, reward, terms, terminated, truncated):
    """:func:`fleet_range` for all the vehicles, CHUNK at a time spread over the cores."""
    n = actions.shape[0]
    for c in prange((n + CHUNK - 1) // CHUNK):
        fleet_range(c * CHUNK, min(n, (c + 1) * CHUNK), resets_only, actions, pending, n_steps, period_us, n_sub,
                    iface, mix, minv, w2_max, lim, crit, dt, times, points, yaws, ref_mode, weights, faults, worlds,
                    plant_p, plant_mix, plant_w2, x, xm, xs, wmot, k, wst, status, cst, out, acc, steps, act_prev, obs,
                    reward, terms, terminated, truncated)
