"""State-estimate errors: what the companion receives is an estimate of the state, not the state.

A real autopilot sends its estimator's output (PX4: EKF2's), which is noisy, biased, late and sampled. Four
channels of the paper's state, each with its own errors:

    channel   components (paper state)            units
    attitude  phi, theta, psi                     rad
    rates     phi', theta', psi'                  rad/s
    position  x, y, z (ENU)                       m
    velocity  x', y', z' (ENU)                    m/s

and per channel: white noise (standard deviation), a bias that random-walks (standard deviation growth per
sqrt(s), in steps every 0.1 s), a latency (rounded to whole control periods: the estimate describes the state
that long ago) and an output rate (the estimate is refreshed at the first control step at or after each of its
output instants and held between them; every control step when 0).

The plant applies the errors before it encodes the state, so both state sources (ATTITUDE + LOCAL_POSITION_NED
and HIL_STATE_QUATERNION) carry the same estimate, and the in-process loops call the same kernel on the same
counters: a seeded flight is bit-identical in every path. The verdict keeps judging the true state.

Presets (``--state-noise``), values per channel (white sd, bias walk per sqrt(s), latency s, rate Hz):

- ``none``: the exact state (the paper's reading).
- ``px4-ekf``: the order of PX4 EKF2's output errors with GNSS, taken from its default noise parameters:
  attitude 0.005 rad (0.3 deg) / 1e-4 rad per sqrt(s); rates 0.015 rad/s (EKF2_GYR_NOISE, gyro noise passes to
  the published angular velocity) / 1e-3 (EKF2_GYR_B_NOISE); position 0.1 m / 0.02 m per sqrt(s) (GNSS
  position drift well inside EKF2_GPS_P_NOISE = 0.5 m); velocity 0.05 m/s / 0.005 (EKF2_GPS_V_NOISE = 0.3 m/s
  fused at 5-10 Hz); latency 4 ms (one period of the output predictor) on every channel.
- ``mocap``: a motion-capture system (Vicon / OptiTrack class, as RotorPy's ``MotionCapture`` sensor): position
  0.5 mm, attitude 0.1 deg (0.0017 rad), velocity and rates from differencing 0.005 m/s and 0.005 rad/s, no bias,
  8 ms latency (two periods at 250 Hz), 100 Hz.
- ``FILE``: a YAML file with the four channels as keys, each a mapping of ``white``, ``bias_walk``,
  ``latency_s`` and ``rate_hz`` (missing keys are 0).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadrotor.config_file import read_mapping
from quadrotor.jit import borrowing_kernel
from quadrotor.prng import normal_pair

CHANNELS = ("attitude", "rates", "position", "velocity")
CHANNEL_COMPONENTS = ((0, 2, 4), (1, 3, 5), (6, 8, 10), (7, 9, 11))
NOISE_PRESETS = ("none", "px4-ekf", "mocap")
MAX_DELAY = 63  # control periods of latency the ring buffer holds (252 ms at 250 Hz)

# Parameter vector: [on, then per channel: white sd, bias step sd, delay periods, output period us (0: each step),
# control period us, bias update period in steps].
EP_ON = 0
EP_WHITE, EP_BIAS, EP_DELAY, EP_OUT_US = range(4)
N_EP_CHANNEL = 4
N_ESTIMATE = 1 + 4 * N_EP_CHANNEL + 2
EP_PERIOD_US, EP_BIAS_EVERY = N_ESTIMATE - 2, N_ESTIMATE - 1
# The bias walks in steps of this long: its drift over 0.1 s is far below the white noise, and a draw per control
# period would cost as much as the white noise itself.
BIAS_UPDATE_S = 0.1
# State vector: bias[12], held[12], this step's white and bias draws [12 + 12], ring[(MAX_DELAY + 1) * 12].
ES_BIAS, ES_HELD, ES_ZW, ES_ZB, ES_RING = 0, 12, 24, 36, 48
N_ESTIMATE_STATE = ES_RING + (MAX_DELAY + 1) * 12
STREAM_WHITE, STREAM_BIAS = 100, 200  # + pair index 0-5 (normal pairs for components 2q, 2q + 1)


class EstimateError(ValueError):
    pass


@dataclass(frozen=True)
class ChannelErrors:
    white: float = 0.0
    bias_walk: float = 0.0
    latency_s: float = 0.0
    rate_hz: float = 0.0

    def check(self, name: str) -> None:
        for key, value, hi in (("white", self.white, 100.0), ("bias_walk", self.bias_walk, 100.0),
                               ("latency_s", self.latency_s, 10.0), ("rate_hz", self.rate_hz, 10000.0)):
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                    and 0.0 <= value <= hi):
                raise EstimateError(f"state noise {name}.{key} = {value!r} is out of range; allowed [0, {hi:g}]")


@dataclass(frozen=True)
class StateNoise:
    name: str = "none"
    attitude: ChannelErrors = field(default_factory=ChannelErrors)
    rates: ChannelErrors = field(default_factory=ChannelErrors)
    position: ChannelErrors = field(default_factory=ChannelErrors)
    velocity: ChannelErrors = field(default_factory=ChannelErrors)

    def __post_init__(self) -> None:
        for ch in CHANNELS:
            getattr(self, ch).check(ch)

    @property
    def active(self) -> bool:
        return any(getattr(self, ch) != ChannelErrors() for ch in CHANNELS)

    def vector(self, period_us: int) -> np.ndarray:
        v = np.zeros(N_ESTIMATE)
        if not self.active:
            return v
        v[EP_ON] = 1.0
        dt = period_us * 1e-6
        bias_every = max(1, round(BIAS_UPDATE_S / dt))
        for c, ch in enumerate(CHANNELS):
            e: ChannelErrors = getattr(self, ch)
            at = 1 + c * N_EP_CHANNEL
            delay = round(e.latency_s / dt)
            if delay > MAX_DELAY:
                raise EstimateError(f"state noise {ch}.latency_s = {e.latency_s!r} is out of range; allowed up to "
                                    f"{MAX_DELAY} control periods ({MAX_DELAY * dt:g} s)")
            v[at + EP_WHITE] = e.white
            v[at + EP_BIAS] = e.bias_walk * math.sqrt(bias_every * dt)
            v[at + EP_DELAY] = delay
            v[at + EP_OUT_US] = 1e6 / e.rate_hz if e.rate_hz > 0.0 else 0.0
        v[EP_PERIOD_US] = period_us
        v[EP_BIAS_EVERY] = bias_every
        return v

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _preset(name: str) -> StateNoise:
    if name == "none":
        return StateNoise()
    if name == "px4-ekf":
        return StateNoise("px4-ekf", ChannelErrors(0.005, 1e-4, 0.004), ChannelErrors(0.015, 1e-3, 0.004),
                          ChannelErrors(0.1, 0.02, 0.004), ChannelErrors(0.05, 0.005, 0.004))
    if name == "mocap":
        return StateNoise("mocap", ChannelErrors(0.0017, 0.0, 0.008, 100.0), ChannelErrors(0.005, 0.0, 0.008, 100.0),
                          ChannelErrors(0.0005, 0.0, 0.008, 100.0), ChannelErrors(0.005, 0.0, 0.008, 100.0))
    raise EstimateError(f"state noise {name!r} is not known")


def load_state_noise(name_or_path: str) -> StateNoise:
    """A preset (none, px4-ekf, mocap) or a YAML file."""
    if name_or_path in NOISE_PRESETS:
        return _preset(name_or_path)
    path = Path(name_or_path)
    if not path.suffix or not path.exists():
        raise EstimateError(f"state noise {name_or_path!r} is neither a preset ({', '.join(NOISE_PRESETS)}) "
                            "nor a YAML file")
    raw = read_mapping(path, "state noise", EstimateError)
    unknown = sorted(set(raw) - set(CHANNELS))
    if unknown:
        raise EstimateError(f"state noise {path}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(CHANNELS)}")
    chans: dict[str, ChannelErrors] = {}
    for ch in CHANNELS:
        d = raw.get(ch) or {}
        if not isinstance(d, dict):
            raise EstimateError(f"state noise {path}: {ch} must be a mapping")
        bad = sorted(set(d) - {"white", "bias_walk", "latency_s", "rate_hz"})
        if bad:
            raise EstimateError(f"state noise {path}: {ch}: unknown key(s) {', '.join(bad)}; allowed: white, "
                                "bias_walk, latency_s, rate_hz")
        try:
            chans[ch] = ChannelErrors(**{k: float(v) for k, v in d.items()})
        except (TypeError, ValueError):
            raise EstimateError(f"state noise {path}: {ch}: values must be numbers") from None
    return StateNoise(str(path), **chans)


@borrowing_kernel
def estimate_into(ep: np.ndarray, seed: float, step: int, x: np.ndarray, es: np.ndarray, out: np.ndarray) -> None:
    """The estimate the autopilot publishes at control step ``step`` for true state ``x``; call once per step, in
    order. A non-finite state passes through (the crash shows as it is)."""
    finite = True
    for j in range(12):
        if not math.isfinite(x[j]):
            finite = False
    if ep[EP_ON] == 0.0 or not finite:
        for j in range(12):
            out[j] = x[j]
        return
    n_ring = MAX_DELAY + 1
    slot = step % n_ring
    for j in range(12):
        es[ES_RING + slot * 12 + j] = x[j]
    # which channels refresh now, and whether any draws are needed (in pairs: both Box-Muller outputs are used)
    any_white = False
    any_bias = False
    for c in range(4):
        at = 1 + c * N_EP_CHANNEL
        out_us = ep[at + EP_OUT_US]
        refresh = True
        if out_us > 0.0 and step > 0:
            period_us = ep[EP_PERIOD_US]
            refresh = (step * period_us) // out_us != ((step - 1) * period_us) // out_us
        out[c] = 1.0 if refresh else 0.0  # scratch until the estimate is written below
        if refresh and ep[at + EP_WHITE] != 0.0:
            any_white = True
        if ep[at + EP_BIAS] != 0.0:
            any_bias = True
    refreshes = (out[0], out[1], out[2], out[3])
    if any_white:
        for q in range(6):
            es[ES_ZW + 2 * q], es[ES_ZW + 2 * q + 1] = normal_pair(seed, STREAM_WHITE + q, step)
    walk = any_bias and step > 0 and step % int(ep[EP_BIAS_EVERY]) == 0
    if walk:
        for q in range(6):
            es[ES_ZB + 2 * q], es[ES_ZB + 2 * q + 1] = normal_pair(seed, STREAM_BIAS + q, step)
    for c in range(4):
        at = 1 + c * N_EP_CHANNEL
        white = ep[at + EP_WHITE]
        bias_sd = ep[at + EP_BIAS]
        src = step - int(ep[at + EP_DELAY])
        if src < 0:
            src = 0
        src_slot = src % n_ring
        refresh = refreshes[c] != 0.0
        for m in range(3):
            j = 2 * m if c == 0 else (2 * m + 1 if c == 1 else (6 + 2 * m if c == 2 else 7 + 2 * m))
            if step == 0:
                es[ES_BIAS + j] = 0.0
            elif walk and bias_sd != 0.0:
                es[ES_BIAS + j] += bias_sd * es[ES_ZB + j]
            if refresh:
                v = es[ES_RING + src_slot * 12 + j] + es[ES_BIAS + j]
                if white != 0.0:
                    v += white * es[ES_ZW + j]
                es[ES_HELD + j] = v
    for j in range(12):
        out[j] = es[ES_HELD + j]
