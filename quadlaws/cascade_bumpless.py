"""The built-in cascades' hand-over hook (``Law.bumpless``, the contract of :class:`quadlaws.law.Handover`).

At the switch the new law takes over the output stage as it is (the saturation filter's state u_sat, the last
motor commands, the clip counters) and its integrators are chosen so that, for the state and reference of the
switch step, its command equals what the filter already holds:
- z: u1_cmd = F_sat; x, y: the virtual inputs (u_x, u_y) that give the phi_d, theta_d the old law last commanded
  (Eq. 4 run forwards); phi, theta, psi: the torques = tau_sat.
Channels are solved in the cascade's order (z, then x and y, whose division uses u1, then the attitude channels,
which use phi_d, theta_d), each from two runs of the real kernel (``Handover.probe``), because each channel's
command is affine in its own integrator: for PID with slope kI everywhere, for CISMC inside the boundary layer
|s| <= mu, where sigma' = k1 e1 + e2 does not depend on sigma. A CISMC target outside what the boundary layer
reaches takes the nearer edge of the layer (outside it the conditional integrator does not integrate anyway). A
PID channel with kI = 0 (Table 4: x, y, phi, theta) has nothing to adjust; there the first command can differ, and
the saturation filter's rate limits bound how fast u moves.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from quadlaws.cascade_layout import COUNTERS, L_CLIP_ASIN, L_CLIP_U1, L_INTEGRAL, L_SIGMA, OPT_YAW_MEASURED
from quadrotor.frames import wrap_pi

if TYPE_CHECKING:  # for the annotations only: quadlaws.law is the contract, this module one law's hook
    from quadlaws.law import Handover, LawCommand

X, Y, Z, PHI, THETA, PSI = range(6)


def _yaw_inv(h: Handover, out: LawCommand) -> float:
    return float(h.x[4]) if h.prm[OPT_YAW_MEASURED] != 0.0 else float(out.ref[9])


def _virtual_inputs(phi_d: float, theta_d: float, psi: float) -> tuple[float, float]:
    """Eq. (4) forwards: the thrust direction of phi_d, theta_d at yaw psi."""
    ux = math.cos(phi_d) * math.sin(theta_d) * math.cos(psi) + math.sin(phi_d) * math.sin(psi)
    uy = math.cos(phi_d) * math.sin(theta_d) * math.sin(psi) - math.sin(phi_d) * math.cos(psi)
    return ux, uy


def _errors(ch: int, out: LawCommand, xm: np.ndarray) -> tuple[float, float]:
    ref = out.ref
    if ch == X:
        return xm[6] - ref[0], xm[7] - ref[3]
    if ch == Y:
        return xm[8] - ref[1], xm[9] - ref[4]
    if ch == Z:
        return xm[10] - ref[2], xm[11] - ref[5]
    if ch == PHI:
        return xm[0] - out.att[0], xm[1]
    if ch == THETA:
        return xm[2] - out.att[1], xm[3]
    return wrap_pi(xm[4] - ref[9]), xm[5]


def _cismc_table(h: Handover) -> np.ndarray:
    g = h.gains
    return (g.cismc if hasattr(g, "cismc") else g).table  # aftc keeps its passive CISMC gains


def _bracket(kind: str, h: Handover, ch: int, out: LawCommand) -> tuple[float, float] | None:
    """Two integrator values between which the channel's command is affine; None if it has no integrator."""
    if kind == "cismc":  # CISMC channels (also under laws built on CISMC)
        k0, k1, _, mu = _cismc_table(h)[ch]
        e1, e2 = _errors(ch, out, h.x)
        return (-mu - k1 * e1 - e2) / k0, (mu - k1 * e1 - e2) / k0
    if h.gains.gains[ch, 1] == 0.0:
        return None
    return 0.0, 1.0


def _solve(kind: str, h: Handover, channels: list[int], targets: Sequence[float],
           observe: Callable[[LawCommand], Sequence[float]], base_out: LawCommand) -> None:
    base = L_SIGMA if kind == "cismc" else L_INTEGRAL
    st = h.state
    brackets = {ch: _bracket(kind, h, ch, base_out) for ch in channels}
    live = [ch for ch in channels if brackets[ch] is not None]
    if not live:
        return
    sa, sb = st.copy(), st.copy()
    for ch in live:
        sa[base + ch], sb[base + ch] = brackets[ch]  # type: ignore[misc]
    ya = observe(h.probe(sa))
    yb = observe(h.probe(sb))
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
        st[base + ch] = a + frac * (b - a)


def cascade_bumpless(kind: str, h: Handover) -> None:
    """Integrators ``kind`` ("cismc": sigma, "pid": integral) solved channel by channel so that the first command
    equals the filter state ``h.u_sat``."""
    if h.old_law.counters == COUNTERS:  # from another built-in cascade: its clip counters carry on
        for i in (L_CLIP_U1, L_CLIP_ASIN):
            h.state[i] = h.old_state[i]
    u_sat = h.u_sat
    phi_d_old, theta_d_old = h.old_attitude

    out0 = h.probe(h.state)
    _solve(kind, h, [Z], [float(u_sat[0])], lambda o: [o.u_cmd[0]], out0)
    out1 = h.probe(h.state)
    ux_t, uy_t = _virtual_inputs(phi_d_old, theta_d_old, _yaw_inv(h, out1))
    _solve(kind, h, [X, Y], [ux_t, uy_t], lambda o: _virtual_inputs(o.att[0], o.att[1], _yaw_inv(h, o)), out1)
    out2 = h.probe(h.state)
    _solve(kind, h, [PHI, THETA, PSI], [float(u_sat[1]), float(u_sat[2]), float(u_sat[3])],
           lambda o: [o.u_cmd[1], o.u_cmd[2], o.u_cmd[3]], out2)


def cismc_bumpless(h: Handover) -> None:
    """cismc's and aftc's hook: their conditional integrators sigma."""
    cascade_bumpless("cismc", h)


def pid_bumpless(h: Handover) -> None:
    """pid's hook: its integrals."""
    cascade_bumpless("pid", h)
