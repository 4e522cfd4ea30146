"""A learned policy as a control law: a multilayer perceptron in a ``.npz`` file, flown by a compiled step.

One home for what the policy sees and what its action means, shared by the training environments
(:mod:`quadftc.learn`) and the law, so that they cannot drift apart:

- :func:`policy_observation` builds the observation from what a law's step receives (the measured state, the
  reference now, the last motor commands); its layout is :data:`OBS_FIELDS` followed by the preview and the motors;
- :func:`command` maps an action in [-1, 1]^4 (:func:`policy_output`) to the virtual control u (the saturation
  filter's position range; then the framework's filter and inverse mixer), to u through the inverse mixer alone,
  or to motor w^2 ([0, w2max]);
- :func:`mlp_forward` is the network, on the parameter vector :func:`pack_policy` lays out.

The preview is kinematic: the reference's own velocity and acceleration carried ``h`` seconds ahead
(v h + a h^2 / 2 for each horizon h), because a law's step receives the reference at t only (quadlaws.law). It is
exact on a ramp's straight legs and blind to its corners.

The file (:func:`save_policy`, :func:`load_policy_file`): arrays ``W0, b0, W1, b1, ...`` (W_i of shape
(out, in)), ``obs_mean``, ``obs_scale`` (the policy sees clip((obs - mean) / scale, -obs_clip, obs_clip)),
``obs_clip`` (0: none), ``horizons`` (s), ``action_lo``, ``action_hi`` (the physical range a = -1 and a = +1
stand for), ``minv`` (the inverse mixer, for ``u-unfiltered``), ``w2_max`` (the motor normalisation of the
observation), and the strings ``activation`` (``tanh``/``relu``, hidden layers), ``output_activation``
(``identity``/``tanh``; the result is clipped to [-1, 1] either way) and ``action`` (``u``/``u-unfiltered``/``w2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadlaws.law import Law, LawContext, LawError
from quadrotor.jit import inline_kernel, kernel

# u: the virtual control through the framework's saturation filter and inverse mixer (a law of output "u");
# u-unfiltered: the virtual control through the inverse mixer alone; w2: the motors' squared speeds.
ACTIONS = ("u", "u-unfiltered", "w2")
ACTIVATIONS = ("tanh", "relu")
OUTPUT_ACTIVATIONS = ("identity", "tanh")
MAX_HORIZONS = 8
# The observation, before the preview and the motors: the measured state (quadrotor.model's order, ENU), the
# position error (measured minus reference) and the reference vector (quadlaws.reference's layout).
OBS_FIELDS = ("phi", "dphi", "theta", "dtheta", "psi", "dpsi", "x", "dx", "y", "dy", "z", "dz",
              "ex", "ey", "ez",
              "ref_x", "ref_y", "ref_z", "ref_dx", "ref_dy", "ref_dz", "ref_ddx", "ref_ddy", "ref_ddz", "ref_psi")
OBS_UNITS = ("rad", "rad/s", "rad", "rad/s", "rad", "rad/s", "m", "m/s", "m", "m/s", "m", "m/s",
             "m", "m", "m",
             "m", "m", "m", "m/s", "m/s", "m/s", "m/s^2", "m/s^2", "m/s^2", "rad")
N_OBS_FIXED = len(OBS_FIELDS)
DEFAULT_HORIZONS = (0.2, 0.5, 1.0)

# Parameter vector (a law's prm): header, horizons, action range, normalisation, then the layers.
(H_N_OBS, H_N_LAYERS, H_ACT, H_OUT_ACT, H_ACTION, H_W2MAX, H_N_H, H_OBS_CLIP, H_MAX_WIDTH) = range(9)
H_ACT_LO = 9
H_ACT_HI = H_ACT_LO + 4
H_MINV = H_ACT_HI + 4  # the inverse mixer, row-major, for u-unfiltered
H_HORIZONS = H_MINV + 16
H_MEAN = H_HORIZONS + MAX_HORIZONS  # n_obs means, n_obs scales, then per layer [n_in, n_out, W (row-major), b]


def n_observation(n_horizons: int) -> int:
    return N_OBS_FIXED + 3 * n_horizons + 4


def observation_fields(horizons: tuple[float, ...]) -> list[str]:
    preview = [f"preview_{a}_{h:g}s" for h in horizons for a in ("x", "y", "z")]
    return [*OBS_FIELDS, *preview, "w2_1", "w2_2", "w2_3", "w2_4"]


@inline_kernel
def policy_observation(xm: np.ndarray, ref: np.ndarray, w2: np.ndarray, w2_max: float, horizons: np.ndarray,
                       n_h: int, obs: np.ndarray) -> None:
    """The observation of the measured state ``xm``, the reference ``ref`` at its time and the last motor commands
    ``w2`` (paper units; divided by ``w2_max``), with a preview at the first ``n_h`` of ``horizons``. A non-finite
    component (a state that diverged, in the period that crashes) reads as 0, so that no NaN reaches a learner's
    statistics; a law never flies on after that period."""
    for j in range(12):
        obs[j] = xm[j]
    obs[12] = xm[6] - ref[0]
    obs[13] = xm[8] - ref[1]
    obs[14] = xm[10] - ref[2]
    for j in range(10):
        obs[15 + j] = ref[j]
    o = N_OBS_FIXED
    for i in range(n_h):
        h = horizons[i]
        for a in range(3):
            obs[o + 3 * i + a] = ref[3 + a] * h + 0.5 * ref[6 + a] * h * h
    o += 3 * n_h
    for i in range(4):
        obs[o + i] = w2[i] / w2_max
    for j in range(o + 4):
        if not math.isfinite(obs[j]):
            obs[j] = 0.0


@inline_kernel
def policy_output(action: np.ndarray, lo: np.ndarray, hi: np.ndarray, out: np.ndarray) -> None:
    """The physical command of an action: a_i clipped to [-1, 1] (NaN to 0), lo_i + (a_i + 1) (hi_i - lo_i) / 2."""
    for i in range(4):
        a = action[i]
        if not (a >= -1.0):
            a = -1.0 if a < 0.0 else 0.0  # NaN compares false both ways: the middle of the range
        elif a > 1.0:
            a = 1.0
        out[i] = lo[i] + (a + 1.0) * 0.5 * (hi[i] - lo[i])


@inline_kernel
def observe(xm: np.ndarray, ref: np.ndarray, w2: np.ndarray, prm: np.ndarray, obs: np.ndarray) -> None:
    """:func:`policy_observation` with the horizons and motor normalisation of ``prm`` (:func:`interface_vector`)."""
    policy_observation(xm, ref, w2, prm[H_W2MAX], prm[H_HORIZONS:H_HORIZONS + MAX_HORIZONS], int(prm[H_N_H]), obs)


@inline_kernel
def command(action: np.ndarray, prm: np.ndarray, tmp: np.ndarray, out: np.ndarray) -> None:
    """The command an action stands for under ``prm``'s action mode: u or w2 by :func:`policy_output`, or for
    u-unfiltered the inverse mixer's w^2 of that u. ``tmp``: 4 floats of scratch."""
    policy_output(action, prm[H_ACT_LO:H_ACT_LO + 4], prm[H_ACT_HI:H_ACT_HI + 4], tmp)
    if int(prm[H_ACTION]) == 1:
        for i in range(4):
            r = H_MINV + 4 * i
            out[i] = prm[r] * tmp[0] + prm[r + 1] * tmp[1] + prm[r + 2] * tmp[2] + prm[r + 3] * tmp[3]
    else:
        for i in range(4):
            out[i] = tmp[i]


def interface_vector(horizons: tuple[float, ...], action: str, action_lo: np.ndarray, action_hi: np.ndarray,
                     w2_max: float, minv: np.ndarray) -> np.ndarray:
    """The header of a parameter vector that :func:`observe` and :func:`command` read: the observation's
    horizons and motor normalisation, the action's mode, range and inverse mixer (the network's fields zero)."""
    head = np.zeros(H_MEAN)
    head[H_N_OBS] = n_observation(len(horizons))
    head[H_ACTION] = ACTIONS.index(action)
    head[H_W2MAX] = w2_max
    head[H_N_H] = len(horizons)
    head[H_ACT_LO:H_ACT_LO + 4] = action_lo
    head[H_ACT_HI:H_ACT_HI + 4] = action_hi
    head[H_MINV:H_MINV + 16] = np.asarray(minv, dtype=float).reshape(16)
    head[H_HORIZONS:H_HORIZONS + len(horizons)] = horizons
    return head


@inline_kernel
def mlp_forward(prm: np.ndarray, obs: np.ndarray, scratch: np.ndarray, action: np.ndarray) -> None:
    """The network of ``prm`` (:func:`pack_policy`) on ``obs``: normalised, hidden layers with their activation,
    the output layer with its own; writes the four actions (unclipped). ``scratch``: 2 x the widest layer."""
    n_obs = int(prm[H_N_OBS])
    n_layers = int(prm[H_N_LAYERS])
    act = int(prm[H_ACT])
    out_act = int(prm[H_OUT_ACT])
    clip = prm[H_OBS_CLIP]
    width = int(prm[H_MAX_WIDTH])
    for j in range(n_obs):
        v = (obs[j] - prm[H_MEAN + j]) / prm[H_MEAN + n_obs + j]
        if clip > 0.0:
            v = -clip if v < -clip else (clip if v > clip else v)
        scratch[j] = v
    src = 0
    o = H_MEAN + 2 * n_obs
    for layer in range(n_layers):
        n_in = int(prm[o])
        n_out = int(prm[o + 1])
        w = o + 2
        b = w + n_in * n_out
        dst = width - src
        last = layer == n_layers - 1
        for r in range(n_out):
            s = prm[b + r]
            row = w + r * n_in
            for c in range(n_in):
                s += prm[row + c] * scratch[src + c]
            if not last:
                s = math.tanh(s) if act == 0 else (s if s > 0.0 else 0.0)
            elif out_act == 1:
                s = math.tanh(s)
            scratch[dst + r] = s
        src = dst
        o = b + n_out
    for i in range(4):
        action[i] = scratch[src + i]


@kernel
def policy_step(t: float, x: np.ndarray, ref: np.ndarray, prm: np.ndarray, p: np.ndarray, dt: float,
                esc: np.ndarray, w2: np.ndarray, st: np.ndarray, u: np.ndarray, att: np.ndarray) -> None:
    """The law's step (quadlaws.law.step_signature): observation, network, action to command. Its state ``st``
    is scratch only: [observation, two layer buffers, action]; nothing carries from one period to the next (the
    last motor commands the observation holds come from the framework, ``w2``)."""
    n_obs = int(prm[H_N_OBS])
    width = int(prm[H_MAX_WIDTH])
    obs = st[0:n_obs]
    scratch = st[n_obs:n_obs + 2 * width]
    action = st[n_obs + 2 * width:n_obs + 2 * width + 4]
    observe(x, ref, w2, prm, obs)
    mlp_forward(prm, obs, scratch, action)
    command(action, prm, scratch, u)


@dataclass(frozen=True)
class Policy:
    """A policy file's contents (see the module docstring)."""

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    obs_mean: np.ndarray
    obs_scale: np.ndarray
    horizons: tuple[float, ...]
    action_lo: np.ndarray
    action_hi: np.ndarray
    w2_max: float
    minv: np.ndarray = field(default_factory=lambda: np.zeros((4, 4)))
    action: str = "u"
    activation: str = "tanh"
    output_activation: str = "identity"
    obs_clip: float = 0.0

    def __post_init__(self) -> None:
        n_obs = n_observation(len(self.horizons))
        if self.action not in ACTIONS:
            raise LawError(f"policy action {self.action!r} is not known; allowed: {', '.join(ACTIONS)}")
        if self.activation not in ACTIVATIONS:
            raise LawError(f"policy activation {self.activation!r} is not known; allowed: {', '.join(ACTIVATIONS)}")
        if self.output_activation not in OUTPUT_ACTIVATIONS:
            raise LawError(f"policy output_activation {self.output_activation!r} is not known; allowed: "
                           f"{', '.join(OUTPUT_ACTIVATIONS)}")
        if not 0 <= len(self.horizons) <= MAX_HORIZONS:
            raise LawError(f"policy horizons: {len(self.horizons)} given; allowed at most {MAX_HORIZONS}")
        if not self.weights or len(self.weights) != len(self.biases):
            raise LawError("policy: give W0, b0, W1, b1, ... (at least one layer, a bias for each)")
        n_in = n_obs
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if w.ndim != 2 or w.shape[1] != n_in or b.shape != (w.shape[0],):
                raise LawError(f"policy layer {i}: W{i} {w.shape} and b{i} {b.shape} do not follow an input of "
                               f"{n_in}; allowed W{i} (out, {n_in}), b{i} (out,)")
            n_in = w.shape[0]
        if n_in != 4:
            raise LawError(f"policy: the last layer gives {n_in} outputs; allowed 4 (the action)")
        for name, v, n in (("obs_mean", self.obs_mean, n_obs), ("obs_scale", self.obs_scale, n_obs),
                           ("action_lo", self.action_lo, 4), ("action_hi", self.action_hi, 4)):
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise LawError(f"policy {name}: shape {v.shape}; allowed ({n},) finite values")
        if not np.all(self.obs_scale > 0.0):
            raise LawError("policy obs_scale: allowed values > 0")
        for arr in (*self.weights, *self.biases):
            if not np.all(np.isfinite(arr)):
                raise LawError("policy: the weights hold a non-finite value")
        if self.minv.shape != (4, 4) or not np.all(np.isfinite(self.minv)):
            raise LawError(f"policy minv: shape {self.minv.shape}; allowed (4, 4) finite values")
        if self.action == "u-unfiltered" and not np.any(self.minv):
            raise LawError("policy action u-unfiltered needs minv, the inverse mixer its environment used")
        if not (math.isfinite(self.w2_max) and self.w2_max > 0.0):
            raise LawError(f"policy w2_max {self.w2_max!r}: allowed > 0")

    @property
    def n_obs(self) -> int:
        return n_observation(len(self.horizons))

    @property
    def max_width(self) -> int:
        return max(self.n_obs, *(w.shape[0] for w in self.weights))

    @property
    def n_state(self) -> int:
        return self.n_obs + 2 * self.max_width + 4

    def vector(self) -> np.ndarray:
        """The law's parameter vector (``prm``), laid out as the H_* offsets say."""
        head = interface_vector(self.horizons, self.action, self.action_lo, self.action_hi, self.w2_max, self.minv)
        head[H_N_LAYERS] = len(self.weights)
        head[H_ACT] = ACTIVATIONS.index(self.activation)
        head[H_OUT_ACT] = OUTPUT_ACTIVATIONS.index(self.output_activation)
        head[H_OBS_CLIP] = self.obs_clip
        head[H_MAX_WIDTH] = self.max_width
        parts = [head, self.obs_mean, self.obs_scale]
        for w, b in zip(self.weights, self.biases, strict=True):
            parts += [np.array([w.shape[1], w.shape[0]], dtype=float), w.ravel(), b]
        return np.ascontiguousarray(np.concatenate(parts), dtype=float)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The network's action for one observation, in numpy (the compiled step computes the same bits)."""
        out = np.zeros(4)
        mlp_forward(self.vector(), np.ascontiguousarray(obs, dtype=float), np.zeros(2 * self.max_width), out)
        return out


def save_policy(path: str | Path, policy: Policy) -> Path:
    """Write ``policy`` to ``path`` (``.npz``), in the layout :func:`load_policy_file` reads."""
    arrays: dict[str, Any] = {f"W{i}": w for i, w in enumerate(policy.weights)}
    arrays.update({f"b{i}": b for i, b in enumerate(policy.biases)})
    path = Path(path)
    np.savez(path, obs_mean=policy.obs_mean, obs_scale=policy.obs_scale, obs_clip=policy.obs_clip,
             horizons=np.array(policy.horizons, dtype=float), action_lo=policy.action_lo,
             action_hi=policy.action_hi, w2_max=policy.w2_max, minv=policy.minv, activation=policy.activation,
             output_activation=policy.output_activation, action=policy.action, **arrays)
    return path


def load_policy_file(path: str | Path) -> Policy:
    """A policy file, checked whole: a missing array or a shape that does not chain names itself."""
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise LawError(f"policy file {str(path)!r} cannot be read: {exc}") from None
    need = ("obs_mean", "obs_scale", "horizons", "action_lo", "action_hi", "w2_max", "action", "W0", "b0")
    missing = [k for k in need if k not in data]
    if missing:
        raise LawError(f"policy file {str(path)!r}: missing {', '.join(missing)}")
    n_layers = 0
    while f"W{n_layers}" in data:
        n_layers += 1

    def text(key: str, default: str) -> str:
        return str(data[key]) if key in data else default

    floats = {k: np.asarray(v, dtype=float) for k, v in data.items() if v.dtype.kind in "fiu"}
    return Policy(weights=tuple(floats[f"W{i}"] for i in range(n_layers)),
                  biases=tuple(floats.get(f"b{i}", np.zeros(0)) for i in range(n_layers)),
                  obs_mean=floats["obs_mean"], obs_scale=floats["obs_scale"],
                  horizons=tuple(float(h) for h in floats["horizons"]), action_lo=floats["action_lo"],
                  action_hi=floats["action_hi"], w2_max=float(floats["w2_max"]),
                  minv=floats.get("minv", np.zeros((4, 4))), action=text("action", "u"),
                  activation=text("activation", "tanh"), output_activation=text("output_activation", "identity"),
                  obs_clip=float(floats["obs_clip"]) if "obs_clip" in floats else 0.0)


def policy_law(spec: str) -> Law:
    """The law of policy file ``spec`` (an absolute path, as quadlaws.registry.canonical makes it)."""
    path = Path(spec)
    if not path.is_file():
        raise LawError(f"controller file {spec!r} does not exist")
    policy = load_policy_file(path)
    prm = policy.vector()

    def pack(_gains: object, _ctx: LawContext) -> np.ndarray:
        return prm

    return Law(name=spec, step=policy_step, n_state=policy.n_state, output="u" if policy.action == "u" else "w2",
               pack=pack,
               summary=f"learned policy: MLP {'-'.join(str(w.shape[0]) for w in policy.weights)} "
                       f"({policy.activation}), action {policy.action}", source=f"policy file {path}")
