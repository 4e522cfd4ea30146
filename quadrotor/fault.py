"""Actuator faults, applied by the plant only (passive fault tolerance: the controller is not told).

One home for the fault model: the CLI flags, the plant's ``SIM_FAULT_*`` parameters, MQTT ``inject_fault`` and
``MAV_CMD_INJECT_FAILURE`` all build a :class:`Fault` of one of these kinds.

``hard-over`` is the paper's fault (Section 2, Fig. 2): from the onset time on, the faulty motor's squared speed
has a lowered upper limit, w_k^2 <= (1 - gamma) [w^2]max. It is not a stuck actuator, and not ArduPilot's
SIM_ENGINE_MUL (which scales the command): below the cap the motor obeys. gamma = 0 is no fault, gamma = 1 a dead
motor. The other kinds are named separately:

- ``loss-of-effectiveness``: the applied w_k^2 is the commanded one times (1 - gamma) (ArduPilot's SIM_ENGINE_MUL).
- ``stuck``: the motor turns at ``level`` x [w^2]max whatever it is told (a seized ESC holding its last throttle).
- ``total-loss``: the motor stops (w_k^2 = 0): a broken propeller or a dead ESC.
- ``intermittent``: a loss of effectiveness gamma (gamma = 1: the motor cuts out) that is on during seeded
  random slots of ``slot_s`` seconds, each on with probability ``duty`` (a loose connector). Whether slot n is on
  is a pure function of (seed, motor, n), so every path sees the same pattern.

Every kind may develop over ``ramp_s`` seconds from its onset: the effective gamma (or, for ``stuck``, the way
from the command to the stuck level; for ``total-loss``, the way to zero) grows linearly from 0 to its value. A
flight may carry several faults at once (any motors, up to :data:`MAX_FAULTS`), applied in order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quadrotor.jit import inline_kernel
from quadrotor.prng import uniform
from quadrotor.protocol import FAULT_CODE_BY_KIND, FAULT_KIND_BY_CODE  # noqa: F401 (re-exported)

FAULT_KINDS = ("none", "hard-over", "loss-of-effectiveness", "stuck", "total-loss", "intermittent")
KIND_NONE, KIND_HARD_OVER, KIND_LOE, KIND_STUCK, KIND_TOTAL_LOSS, KIND_INTERMITTENT = range(6)
# Kinds whose size is gamma (a fault of gamma 0 is no fault); stuck and total-loss act whatever gamma is.
GAMMA_KINDS = ("hard-over", "loss-of-effectiveness", "intermittent")
# The plant's SIM_FAULT_KIND parameter values (0 and 1 as they always were).
MAX_FAULTS = 4
# Layout of one fault's slot in the kernels' fault vector; slot 0's first four keep their historic offsets.
F_KIND, F_MOTOR, F_GAMMA, F_ONSET_US, F_RAMP_US, F_LEVEL, F_SLOT_US, F_DUTY = range(8)
F_STRIDE = 8
F_SEED = MAX_FAULTS * F_STRIDE  # the world seed, for the intermittent kind's slots
N_FAULT = F_SEED + 1
STREAM_INTERMITTENT = 1000  # + motor index: prng stream of an intermittent fault's on/off slots


class FaultError(ValueError):
    pass


@dataclass(frozen=True)
class Fault:
    kind: str = "none"
    motor: int = 1
    gamma: float = 0.0
    onset_s: float = 10.0
    ramp_s: float = 0.0  # the fault develops linearly over this long from its onset
    level: float = 0.0  # stuck: the speed it turns at, as a fraction of [w^2]max
    slot_s: float = 0.1  # intermittent: length of one on/off slot
    duty: float = 0.5  # intermittent: probability that a slot is on

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise FaultError(f"fault kind {self.kind!r} is not known; allowed: {', '.join(FAULT_KINDS)}")
        if self.motor not in (1, 2, 3, 4):
            raise FaultError(f"fault motor {self.motor!r} is out of range; allowed 1, 2, 3, 4")
        _check_unit("fault gamma", self.gamma)
        if not (isinstance(self.onset_s, (int, float)) and math.isfinite(self.onset_s) and self.onset_s >= 0.0):
            raise FaultError(f"fault onset {self.onset_s!r} s is out of range; allowed >= 0")
        if not (isinstance(self.ramp_s, (int, float)) and math.isfinite(self.ramp_s) and 0.0 <= self.ramp_s <= 1e6):
            raise FaultError(f"fault ramp {self.ramp_s!r} s is out of range; allowed [0, 1e6]")
        _check_unit("stuck level", self.level)
        if not (isinstance(self.slot_s, (int, float)) and math.isfinite(self.slot_s) and 1e-3 <= self.slot_s <= 1e3):
            raise FaultError(f"intermittent slot {self.slot_s!r} s is out of range; allowed [0.001, 1000]")
        _check_unit("intermittent duty", self.duty)

    @classmethod
    def hard_over(cls, motor: int, gamma: float, onset_s: float = 10.0) -> Fault:
        return cls("hard-over", motor, gamma, onset_s)

    @property
    def active_kind(self) -> str:
        if self.kind == "none" or (self.kind in GAMMA_KINDS and self.gamma == 0.0):
            return "none"
        return self.kind

    def slot_into(self, v: np.ndarray, at: int) -> None:
        v[at + F_KIND] = FAULT_KINDS.index(self.active_kind)
        v[at + F_MOTOR] = self.motor - 1
        v[at + F_GAMMA] = self.gamma
        v[at + F_ONSET_US] = round(self.onset_s * 1e6)
        v[at + F_RAMP_US] = round(self.ramp_s * 1e6)
        v[at + F_LEVEL] = self.level
        v[at + F_SLOT_US] = round(self.slot_s * 1e6)
        v[at + F_DUTY] = self.duty

    def vector(self, seed: int = 0) -> np.ndarray:
        return fault_vector((self,), seed)

    def as_dict(self) -> dict[str, object]:
        d: dict[str, object] = {"kind": self.active_kind, "motor": self.motor, "gamma": self.gamma,
                                "onset_s": self.onset_s}
        if self.ramp_s:
            d["ramp_s"] = self.ramp_s
        if self.kind == "stuck":
            d["level"] = self.level
        if self.kind == "intermittent":
            d["slot_s"] = self.slot_s
            d["duty"] = self.duty
        return d


def _check_unit(what: str, value: object) -> None:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            and 0.0 <= value <= 1.0):
        raise FaultError(f"{what} {value!r} is out of range; allowed [0, 1]")


def fault_vector(faults: Sequence[Fault], seed: int = 0) -> np.ndarray:
    """The kernels' fault vector for up to :data:`MAX_FAULTS` faults (unused slots are kind none)."""
    if len(faults) > MAX_FAULTS:
        raise FaultError(f"{len(faults)} faults given; at most {MAX_FAULTS} at once")
    v = np.zeros(N_FAULT)
    for i, f in enumerate(faults):
        f.slot_into(v, i * F_STRIDE)
    v[F_SEED] = float(seed)
    return v


def parse_fault_spec(text: str) -> Fault:
    """``KIND:MOTOR[:key=value,...]``, e.g. ``stuck:2:level=0.6,onset=12`` or ``intermittent:3:gamma=1,duty=0.3``.

    Keys: gamma, onset (s), ramp (s), level, slot (s), duty."""
    parts = text.split(":", 2)
    if len(parts) < 2:
        raise FaultError(f"fault {text!r} is not KIND:MOTOR[:key=value,...]; kinds: {', '.join(FAULT_KINDS[1:])}")
    kind = parts[0].strip()
    try:
        motor = int(parts[1])
    except ValueError:
        raise FaultError(f"fault {text!r}: motor {parts[1]!r} is not 1-4") from None
    keys = {"gamma": "gamma", "onset": "onset_s", "ramp": "ramp_s", "level": "level", "slot": "slot_s",
            "duty": "duty"}
    values: dict[str, float] = {}
    if len(parts) == 3 and parts[2].strip():
        for item in parts[2].split(","):
            key, sep, val = item.partition("=")
            key = key.strip()
            if not sep or key not in keys:
                raise FaultError(f"fault {text!r}: {item!r} is not key=value with key one of {', '.join(keys)}")
            try:
                values[keys[key]] = float(val)
            except ValueError:
                raise FaultError(f"fault {text!r}: {key} = {val!r} is not a number") from None
    if kind == "total-loss":
        values.setdefault("gamma", 1.0)
    return Fault(kind=kind, motor=motor, **values)  # type: ignore[arg-type]


@inline_kernel
def _severity(fault: np.ndarray, at: int, t_us: float) -> float:
    """How far the fault of slot ``at`` has developed at ``t_us``: 0 before its onset, then up to 1 over its ramp."""
    dt = t_us - fault[at + F_ONSET_US]
    if dt < 0.0:
        return 0.0
    ramp = fault[at + F_RAMP_US]
    if ramp > 0.0 and dt < ramp:
        return dt / ramp
    return 1.0


@inline_kernel
def limits_steady(fault: np.ndarray, t_first_us: float, t_last_us: float) -> bool:
    """Whether :func:`apply_motor_limits` gives the same values at every time from ``t_first_us`` to
    ``t_last_us`` (the substeps of one control period) for the same commands: each fault's severity is the same at
    both ends (it only grows, so it is the same in between), and no fault is intermittent (its slots switch)."""
    for f in range(MAX_FAULTS):
        at = f * F_STRIDE
        kind = int(fault[at + F_KIND])
        if kind == KIND_NONE:
            continue
        if kind == KIND_INTERMITTENT or _severity(fault, at, t_first_us) != _severity(fault, at, t_last_us):
            return False
    return True


@inline_kernel
def apply_motor_limits(w2_cmd: np.ndarray, t_us: float, fault: np.ndarray, w2_max: float,
                       w2_out: np.ndarray, cap_out: np.ndarray) -> None:
    """The squared speeds the motors are driven to: clipped to [0, cap], cap = w2_max or the faults' limit."""
    for i in range(4):
        c = w2_cmd[i]
        if not (c > 0.0):  # also catches NaN: a motor told nonsense stops
            c = 0.0
        cap = w2_max
        for f in range(MAX_FAULTS):
            at = f * F_STRIDE
            kind = int(fault[at + F_KIND])
            if kind == KIND_NONE or int(fault[at + F_MOTOR]) != i:
                continue
            s = _severity(fault, at, t_us)
            if s == 0.0:
                continue
            if kind == KIND_HARD_OVER:
                g = fault[at + F_GAMMA] if s == 1.0 else s * fault[at + F_GAMMA]
                cap = min(cap, (1.0 - g) * w2_max)
            elif kind == KIND_LOE:
                g = fault[at + F_GAMMA] if s == 1.0 else s * fault[at + F_GAMMA]
                c = c * (1.0 - g)
                cap = min(cap, (1.0 - g) * w2_max)
            elif kind == KIND_STUCK:
                target = fault[at + F_LEVEL] * w2_max
                c = target if s == 1.0 else c + s * (target - c)
                cap = max(c, 0.0)
            elif kind == KIND_TOTAL_LOSS:
                c = c * (1.0 - s)
                cap = min(cap, (1.0 - s) * w2_max)
            elif kind == KIND_INTERMITTENT:
                slot = int((t_us - fault[at + F_ONSET_US]) // fault[at + F_SLOT_US])
                if uniform(fault[F_SEED], STREAM_INTERMITTENT + i, slot) < fault[at + F_DUTY]:
                    g = fault[at + F_GAMMA] if s == 1.0 else s * fault[at + F_GAMMA]
                    c = c * (1.0 - g)
                    cap = min(cap, (1.0 - g) * w2_max)
        cap_out[i] = cap
        w2_out[i] = c if c < cap else cap
