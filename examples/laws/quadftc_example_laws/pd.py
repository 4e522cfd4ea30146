"""pd: the smallest useful quadftc law, and the file to copy to write your own.

A cascade of PD loops: position errors -> desired accelerations -> thrust and attitude references (Eq. 4 for
small angles) -> attitude PD -> torques. It outputs the virtual control u = (F, tau_phi, tau_theta, tau_psi); the
framework puts it through the paper's actuator saturation filter and inverse mixer, exactly as for CISMC and PID.
It knows nothing of faults: it is the baseline a fault-tolerant law should beat.

What to change when you copy it: the gains dataclass (every field becomes a key of the YAML file), ``pack`` (the
gains and airframe values the kernel reads, in a flat float array), ``step`` (your law), ``N_STATE`` (how many
floats of state your step keeps between periods) and the name in ``LAW`` and in your pyproject.toml.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadlaws.law import Law, LawContext
from quadrotor.jit import kernel


@dataclass(frozen=True)
class PdGains:
    # metadata "allowed" = a closed range; quadftc rejects a YAML value outside it, naming the key and the value.
    kp_xy: float = field(default=2.0, metadata={"allowed": (0.0, 1e3)})
    kd_xy: float = field(default=2.8, metadata={"allowed": (0.0, 1e3)})
    kp_z: float = field(default=4.0, metadata={"allowed": (0.0, 1e3)})
    kd_z: float = field(default=4.0, metadata={"allowed": (0.0, 1e3)})
    kp_att: float = field(default=100.0, metadata={"allowed": (0.0, 1e5)})
    kd_att: float = field(default=20.0, metadata={"allowed": (0.0, 1e4)})
    kp_yaw: float = field(default=25.0, metadata={"allowed": (0.0, 1e5)})
    kd_yaw: float = field(default=10.0, metadata={"allowed": (0.0, 1e4)})
    max_tilt: float = field(default=0.5, metadata={"allowed": (0.0, 1.5)})  # rad, bound on phi_d, theta_d


# The parameter vector the kernel reads: the gains in field order, then the airframe's values it needs.
KP_XY, KD_XY, KP_Z, KD_Z, KP_ATT, KD_ATT, KP_YAW, KD_YAW, MAX_TILT, M, G, IX, IY, IZ = range(14)
N_STATE = 0  # a PD keeps no state (a PID would keep its three integrals here)


def pack(g: PdGains, ctx: LawContext) -> np.ndarray:
    af = ctx.airframe  # the controller's nominal model, not the vehicle's true one
    return np.array([g.kp_xy, g.kd_xy, g.kp_z, g.kd_z, g.kp_att, g.kd_att, g.kp_yaw, g.kd_yaw, g.max_tilt,
                     af.m, af.g, af.Ix, af.Iy, af.Iz])


@kernel
def step(t: float, x: np.ndarray, ref: np.ndarray, prm: np.ndarray, p: np.ndarray, dt: float, esc: np.ndarray,
         w2: np.ndarray, st: np.ndarray, u: np.ndarray, att: np.ndarray) -> None:
    """One control period (quadlaws.law.step_signature names every argument). x is the measured state
    [phi, dphi, theta, dtheta, psi, dpsi, x, dx, y, dy, z, dz] in ENU; ref is [x, y, z, dx, dy, dz, ddx, ddy, ddz,
    psi]. Write u and, for the records, att = (phi_d, theta_d). No allocation here: numba compiles this."""
    phi, dphi, theta, dtheta, psi, dpsi = x[0], x[1], x[2], x[3], x[4], x[5]
    # Position loop: the acceleration that would null the errors, with the reference's as feed-forward.
    ax = ref[6] + prm[KP_XY] * (ref[0] - x[6]) + prm[KD_XY] * (ref[3] - x[7])
    ay = ref[7] + prm[KP_XY] * (ref[1] - x[8]) + prm[KD_XY] * (ref[4] - x[9])
    az = ref[8] + prm[KP_Z] * (ref[2] - x[10]) + prm[KD_Z] * (ref[5] - x[11])
    # Thrust: the vertical part of F is F cos(phi) cos(theta); keep the divisor away from 0 when tilted far.
    tilt = max(math.cos(phi) * math.cos(theta), 0.5)
    u[0] = prm[M] * (prm[G] + az) / tilt
    # Eq. (4) for small angles: x'' ~ g (theta cos psi + phi sin psi), y'' ~ g (theta sin psi - phi cos psi).
    s, c = math.sin(psi), math.cos(psi)
    lim = prm[MAX_TILT]
    phi_d = min(max((ax * s - ay * c) / prm[G], -lim), lim)
    theta_d = min(max((ax * c + ay * s) / prm[G], -lim), lim)
    att[0] = phi_d
    att[1] = theta_d
    # Attitude loop: torque = inertia x the angular acceleration a PD asks for.
    u[1] = prm[IX] * (prm[KP_ATT] * (phi_d - phi) - prm[KD_ATT] * dphi)
    u[2] = prm[IY] * (prm[KP_ATT] * (theta_d - theta) - prm[KD_ATT] * dtheta)
    e_psi = math.atan2(math.sin(ref[9] - psi), math.cos(ref[9] - psi))  # wrapped, or a lap would be an error
    u[3] = prm[IZ] * (prm[KP_YAW] * e_psi - prm[KD_YAW] * dpsi)


# The object the entry point names: quadftc reads the gains from YAML (default_gains unless --gains FILE),
# packs them once per flight and calls step every control period, in every path that flies.
LAW = Law(name="pd", gains=PdGains, default_gains=Path(__file__).with_name("pd.yaml"), n_state=N_STATE,
          step=step, pack=pack, output="u", summary="PD cascade, the template law (examples/laws)")
