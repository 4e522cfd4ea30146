"""Switching the control law in flight without a bump (a bumpless transfer).

The framework hands the new law the output stage as it is (the saturation filter's state u_sat, the last motor
commands, the motor-range counter); the law's ``bumpless`` hook, if it has one, chooses its own state. A plain
Python law is reset and, if it has a ``bumpless(t, x, u_sat)`` method, told the filter state. For the built-in
cascades (cismc, pid, aftc) the hook does the following.

At the switch the new law takes over the output stage as it is (the saturation filter's state u_sat, the last
motor commands, the clip counters) and its integrators are chosen so that, for the state and reference of the
switch step, its command equals what the filter already holds:
- z: u1_cmd = F_sat; x, y: the virtual inputs (u_x, u_y) that give the phi_d, theta_d the old law last commanded
  (Eq. 4 run forwards); phi, theta, psi: the torques = tau_sat.
Channels are solved in the cascade's order (z, then x and y, whose division uses u1, then the attitude channels,
which use phi_d, theta_d), each from two runs of the real kernel, because each channel's command is affine in its
own integrator: for PID with slope kI everywhere, for CISMC inside the boundary layer |s| <= mu, where
sigma' = k1 e1 + e2 does not depend on sigma. A CISMC target outside what the boundary layer reaches takes the
nearer edge of the layer (outside it the conditional integrator does not integrate anyway). A PID channel with
kI = 0 (Table 4: x, y, phi, theta) has nothing to adjust; there the first command can differ, and the saturation
filter's rate limits bound how fast u moves.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from quadlaws.builtin_laws import L_CLIP_ASIN, L_CLIP_U1, L_INTEGRAL, L_SIGMA, OPT_YAW_MEASURED
from quadlaws.law_kernels import C_CLIP_W2, C_LAW, C_USAT, C_W2, O_PHID, O_REF, O_THETAD, O_UCMD
from quadrotor.frames import wrap_pi

if TYPE_CHECKING:
    from quadlaws.controller import Controller

X, Y, Z, PHI, THETA, PSI = range(6)


def _probe(ctl: Controller, t: float, xm: np.ndarray, cst: np.ndarray) -> np.ndarray:
    saved = ctl.state.copy()
    ctl.state[:] = cst
    out = ctl.update(t, xm).copy()
    ctl.state[:] = saved
    return out


def _yaw_inv(ctl: Controller, out: np.ndarray, xm: np.ndarray) -> float:
    return float(xm[4]) if ctl.prm[OPT_YAW_MEASURED] != 0.0 else float(out[O_REF + 9])


def _virtual_inputs(phi_d: float, theta_d: float, psi: float) -> tuple[float, float]:
    """Eq. (4) forwards: the thrust direction of phi_d, theta_d at yaw psi."""
    ux = math.cos(phi_d) * math.sin(theta_d) * math.cos(psi) + math.sin(phi_d) * math.sin(psi)
    uy = math.cos(phi_d) * math.sin(theta_d) * math.sin(psi) - math.sin(phi_d) * math.cos(psi)
    return ux, uy


def _errors(ch: int, out: np.ndarray, xm: np.ndarray) -> tuple[float, float]:
    ref = out[O_REF:O_REF + 10]
    if ch == X:
        return xm[6] - ref[0], xm[7] - ref[3]
    if ch == Y:
        return xm[8] - ref[1], xm[9] - ref[4]
    if ch == Z:
        return xm[10] - ref[2], xm[11] - ref[5]
    if ch == PHI:
        return xm[0] - out[O_PHID], xm[1]
    if ch == THETA:
        return xm[2] - out[O_THETAD], xm[3]
    return wrap_pi(xm[4] - ref[9]), xm[5]


def _cismc_table(new: Controller) -> np.ndarray:
    g = new.gains
    return (g.cismc if hasattr(g, "cismc") else g).table  # aftc keeps its passive CISMC gains


def _bracket(kind: str, new: Controller, ch: int, out: np.ndarray, xm: np.ndarray) -> tuple[float, float] | None:
    """Two integrator values between which the channel's command is affine; None if it has no integrator."""
    if kind == "cismc":  # CISMC channels (also under laws built on CISMC)
        k0, k1, _, mu = _cismc_table(new)[ch]
        e1, e2 = _errors(ch, out, xm)
        return (-mu - k1 * e1 - e2) / k0, (mu - k1 * e1 - e2) / k0
    if new.gains.gains[ch, 1] == 0.0:
        return None
    return 0.0, 1.0


def _solve(kind: str, new: Controller, t: float, xm: np.ndarray, cst: np.ndarray, channels: list[int],
           targets: list[float], observe: object, base_out: np.ndarray) -> None:
    base = C_LAW + (L_SIGMA if kind == "cismc" else L_INTEGRAL)
    brackets = {ch: _bracket(kind, new, ch, base_out, xm) for ch in channels}
    live = [ch for ch in channels if brackets[ch] is not None]
    if not live:
        return
    ca, cb = cst.copy(), cst.copy()
    for ch in live:
        ca[base + ch], cb[base + ch] = brackets[ch]  # type: ignore[misc]
    ya = observe(_probe(new, t, xm, ca))  # type: ignore[operator]
    yb = observe(_probe(new, t, xm, cb))  # type: ignore[operator]
    for j, ch in enumerate(channels):
        if ch not in live:
            continue
        a, b = brackets[ch]  # type: ignore[misc]
        slope = yb[j] - ya[j]
        if slope == 0.0 or not math.isfinite(slope):
            continue
        frac = (targets[j] - ya[j]) / slope
        if kind == "cismc":  # CISMC channels (also under laws built on CISMC)
            frac = min(max(frac, 0.0), 1.0)
        cst[base + ch] = a + frac * (b - a)


def cascade_bumpless(kind: str, old: Controller, new: Controller, t: float, xm: np.ndarray, cst: np.ndarray) -> None:
    """The built-in cascades' hook: integrators ``kind`` ("cismc": sigma, "pid": integral) solved channel by
    channel so that the first command equals the filter state ``cst`` already holds."""
    if getattr(old.law, "counters", None) == new.law.counters:  # the same cascade counters carry on
        for i in (L_CLIP_U1, L_CLIP_ASIN):
            cst[C_LAW + i] = old.state[C_LAW + i]
    u_sat = cst[C_USAT:C_USAT + 4].copy()
    phi_d_old, theta_d_old = float(old.out[O_PHID]), float(old.out[O_THETAD])

    out0 = _probe(new, t, xm, cst)
    _solve(kind, new, t, xm, cst, [Z], [float(u_sat[0])], lambda o: [o[O_UCMD]], out0)
    out1 = _probe(new, t, xm, cst)
    ux_t, uy_t = _virtual_inputs(phi_d_old, theta_d_old, _yaw_inv(new, out1, xm))
    _solve(kind, new, t, xm, cst, [X, Y], [ux_t, uy_t],
           lambda o: _virtual_inputs(o[O_PHID], o[O_THETAD], _yaw_inv(new, o, xm)), out1)
    out2 = _probe(new, t, xm, cst)
    _solve(kind, new, t, xm, cst, [PHI, THETA, PSI], [float(u_sat[1]), float(u_sat[2]), float(u_sat[3])],
           lambda o: [o[O_UCMD + 1], o[O_UCMD + 2], o[O_UCMD + 3]], out2)


def bumpless_switch(old: Controller, new: Controller, t: float, xm: np.ndarray) -> None:
    """Initialise ``new`` so that ``new.update(t, xm)`` commands what ``old``'s filter holds now."""
    cst = np.zeros_like(new.state)
    cst[C_USAT:C_USAT + 4] = old.state[C_USAT:C_USAT + 4]
    cst[C_W2:C_W2 + 4] = old.state[C_W2:C_W2 + 4]
    cst[C_CLIP_W2] = old.state[C_CLIP_W2]
    if new.impl is not None:  # a plain Python law
        new.state[:] = cst
        new.impl.reset()
        hook = getattr(new.impl, "bumpless", None)
        if hook is not None:
            hook(t, xm, cst[C_USAT:C_USAT + 4].copy())
    else:
        if new.law.bumpless is not None:
            new.law.bumpless(old, new, t, xm, cst)
        new.state[:] = cst
    new.out[:] = old.out
