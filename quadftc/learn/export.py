"""Policies for an environment's interface: a trained network's numpy weights made into a policy file
(quadlaws.policy) that carries the environment's observation and action settings, so the law it becomes sees and
acts as the environment did. Two small policies of our own serve the tests, the benchmark and a first flight: a
random network and a PD cascade written as one linear layer.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from quadftc.learn.fleet import Fleet
from quadlaws.policy import Policy, observation_fields


def fleet_of(env: Any) -> Fleet:
    """The Fleet under a quadftc environment, through Gymnasium's wrappers."""
    inner = getattr(env, "unwrapped", env)
    fleet = getattr(inner, "fleet", None)
    if not isinstance(fleet, Fleet):
        raise TypeError(f"{env!r} is not a quadftc.learn environment")
    return fleet


def policy_for(env: Any, weights: Sequence[np.ndarray], biases: Sequence[np.ndarray],
               obs_mean: np.ndarray | None = None, obs_scale: np.ndarray | None = None, obs_clip: float = 0.0,
               activation: str = "tanh", output_activation: str = "identity") -> Policy:
    """A policy of layers ``weights[i]`` (out, in) and ``biases[i]`` with ``env``'s observation and action."""
    f = fleet_of(env)
    n = f.n_obs
    return Policy(weights=tuple(np.asarray(w, dtype=float) for w in weights),
                  biases=tuple(np.asarray(b, dtype=float) for b in biases),
                  obs_mean=np.zeros(n) if obs_mean is None else np.asarray(obs_mean, dtype=float),
                  obs_scale=np.ones(n) if obs_scale is None else np.asarray(obs_scale, dtype=float),
                  horizons=f.config.horizons, action_lo=f.action_lo.copy(), action_hi=f.action_hi.copy(),
                  w2_max=float(f.airframe.w2_max), minv=f.minv.copy(), action=f.config.action,
                  activation=activation, output_activation=output_activation, obs_clip=float(obs_clip))


def random_policy(env: Any, hidden: Sequence[int] = (64, 64), seed: int = 0, scale: float = 0.3,
                  activation: str = "tanh") -> Policy:
    """A network of random weights (normal, ``scale`` / sqrt(fan-in)): for tests and the benchmark."""
    rng = np.random.default_rng(seed)
    sizes = [fleet_of(env).n_obs, *hidden, 4]
    ws = [rng.normal(0.0, scale / np.sqrt(a), (b, a)) for a, b in itertools.pairwise(sizes)]
    bs = [rng.normal(0.0, 0.05, b) for b in sizes[1:]]
    return policy_for(env, ws, bs, activation=activation)


def pd_policy(env: Any, kp_xy: float = 2.0, kd_xy: float = 2.8, kp_z: float = 4.0, kd_z: float = 4.0,
              kp_att: float = 100.0, kd_att: float = 20.0, kp_yaw: float = 25.0, kd_yaw: float = 10.0) -> Policy:
    """The PD cascade of docs/laws.md (MyLaw) linearised about hover with psi = 0 and written as one linear layer
    of the observation, for an environment whose action is u: F = m (g + a_z), tau_phi = Ix (kp_att (phi_d - phi)
    - kd_att dphi) with phi_d = -a_y / g, tau_theta likewise with theta_d = a_x / g, tau_psi = Iz (-kp_yaw (psi -
    psi_ref) - kd_yaw dpsi), a_* = -kp e_* - kd (v_* - v_ref,*). Each command c_i becomes the action
    a_i = (2 c_i - lo_i - hi_i) / (hi_i - lo_i) of the environment's range."""
    f = fleet_of(env)
    if f.config.action != "u":
        raise ValueError(f"pd_policy writes u; the environment's action is {f.config.action!r}")
    af = f.airframe
    idx = {name: i for i, name in enumerate(observation_fields(f.config.horizons))}
    n = f.n_obs
    c = np.zeros((4, n))  # rows: F, tau_phi, tau_theta, tau_psi, as linear functions of the observation
    c0 = np.array([af.m * af.g, 0.0, 0.0, 0.0])

    def acc(axis: str, kp: float, kd: float) -> np.ndarray:
        row = np.zeros(n)
        row[idx[f"e{axis}"]] = -kp
        row[idx[f"d{axis}"]] = -kd
        row[idx[f"ref_d{axis}"]] = kd
        row[idx[f"ref_dd{axis}"]] = 1.0
        return row

    ax, ay, az = acc("x", kp_xy, kd_xy), acc("y", kp_xy, kd_xy), acc("z", kp_z, kd_z)
    c[0] = af.m * az
    phi_d, theta_d = -ay / af.g, ax / af.g
    c[1] = af.Ix * kp_att * phi_d
    c[1, idx["phi"]] -= af.Ix * kp_att
    c[1, idx["dphi"]] -= af.Ix * kd_att
    c[2] = af.Iy * kp_att * theta_d
    c[2, idx["theta"]] -= af.Iy * kp_att
    c[2, idx["dtheta"]] -= af.Iy * kd_att
    c[3, idx["psi"]] = -af.Iz * kp_yaw
    c[3, idx["ref_psi"]] = af.Iz * kp_yaw
    c[3, idx["dpsi"]] = -af.Iz * kd_yaw
    lo, hi = f.action_lo, f.action_hi
    w = 2.0 * c / (hi - lo)[:, None]
    b = (2.0 * c0 - lo - hi) / (hi - lo)
    return policy_for(env, [w], [b], activation="tanh")
