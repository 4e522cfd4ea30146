"""The vehicle state as MAVLink messages carry it: encode on the plant's side, decode on the companion's.

The companion flies on what it decodes, not on the plant's float64 state. The in-process simulation applies
:func:`measure`, the same encode + decode, so a lockstep flight through the processes and ``quadftc simulate``
see identical numbers (float32 rounding of ``ATTITUDE`` / ``LOCAL_POSITION_NED``; the integer fields of
``HIL_STATE_QUATERNION``: position to 1e-7 degrees and 1 mm, velocity to 1 cm/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadrotor import frames
from quadrotor.geodetic import Home, enu_to_geodetic, geodetic_to_enu
from quadrotor.mission import f32

STATE_SOURCES = ("standard", "hil")


@dataclass(frozen=True)
class StandardFields:
    """``ATTITUDE`` (roll, pitch, yaw, rollspeed, pitchspeed, yawspeed) and ``LOCAL_POSITION_NED``."""

    roll: float
    pitch: float
    yaw: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float


@dataclass(frozen=True)
class HilFields:
    """The state fields of ``HIL_STATE_QUATERNION``."""

    attitude_quaternion: tuple[float, float, float, float]
    rollspeed: float
    pitchspeed: float
    yawspeed: float
    lat: int
    lon: int
    alt: int
    vx: int
    vy: int
    vz: int


def _ned_attitude(x: np.ndarray) -> tuple[float, float, float, float, float, float]:
    roll, pitch, yaw = frames.euler_enu_to_ned(x[0], x[2], x[4])
    p, q, r = frames.body_rates_from_euler_rates(x[0], x[2], x[1], x[3], x[5])
    return roll, pitch, yaw, p, -q, -r


def _paper_attitude(roll: float, pitch: float, yaw: float, p: float, q_frd: float,
                    r_frd: float) -> tuple[float, float, float, float, float, float]:
    phi, theta, psi = frames.euler_ned_to_enu(roll, pitch, yaw)
    dphi, dtheta, dpsi = frames.euler_rates_from_body_rates(phi, theta, p, -q_frd, -r_frd)
    return phi, dphi, theta, dtheta, psi, dpsi


def encode_standard(x: np.ndarray) -> StandardFields:
    roll, pitch, yaw, p, q, r = _ned_attitude(x)
    return StandardFields(f32(roll), f32(pitch), f32(yaw), f32(p), f32(q), f32(r),
                          f32(x[8]), f32(x[6]), f32(-x[10]), f32(x[9]), f32(x[7]), f32(-x[11]))


def decode_standard(f: StandardFields) -> np.ndarray:
    phi, dphi, theta, dtheta, psi, dpsi = _paper_attitude(f.roll, f.pitch, f.yaw, f.rollspeed, f.pitchspeed,
                                                          f.yawspeed)
    return np.array([phi, dphi, theta, dtheta, psi, dpsi, f.y, f.vy, f.x, f.vx, -f.z, -f.vz])


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(v))))


def encode_hil(x: np.ndarray, home: Home) -> HilFields:
    roll, pitch, yaw, p, q, r = _ned_attitude(x)
    quat = tuple(f32(c) for c in frames.quaternion_from_euler(roll, pitch, yaw))
    lat, lon, alt = enu_to_geodetic(x[6], x[8], x[10], home)
    return HilFields(quat, f32(p), f32(q), f32(r),  # type: ignore[arg-type]
                     int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0)),
                     _i16(x[9] * 100.0), _i16(x[7] * 100.0), _i16(-x[11] * 100.0))


def decode_hil(f: HilFields, home: Home) -> np.ndarray:
    roll, pitch, yaw = frames.euler_from_quaternion(f.attitude_quaternion)
    phi, dphi, theta, dtheta, psi, dpsi = _paper_attitude(roll, pitch, yaw, f.rollspeed, f.pitchspeed, f.yawspeed)
    e, n, u = geodetic_to_enu(f.lat * 1e-7, f.lon * 1e-7, f.alt * 1e-3, home)
    return np.array([phi, dphi, theta, dtheta, psi, dpsi, e, f.vy * 0.01, n, f.vx * 0.01, u, -f.vz * 0.01])


def measure(x: np.ndarray, source: str, home: Home) -> np.ndarray:
    """What the companion sees of the true state ``x`` through the MAVLink messages of ``source``."""
    if not np.all(np.isfinite(x)):
        return np.array(x, dtype=float)
    if source == "standard":
        return decode_standard(encode_standard(x))
    if source == "hil":
        return decode_hil(encode_hil(x, home), home)
    raise ValueError(f"state source {source!r} is not known; allowed: {', '.join(STATE_SOURCES)}")


