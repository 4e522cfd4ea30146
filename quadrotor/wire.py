"""The vehicle state as MAVLink messages carry it: encode on the plant's side, decode on the companion's.

The companion flies on what it decodes, not on the plant's float64 state. The in-process simulation applies
:func:`measure`, the same encode + decode, so a lockstep flight through the processes and ``quadftc simulate``
see identical numbers: float32 rounding of ``ATTITUDE`` / ``LOCAL_POSITION_NED`` (source ``standard``), or the
integer fields of ``HIL_STATE_QUATERNION`` (source ``hil``: position to 1e-7 degrees and 1 mm, velocity to
1 cm/s). The ``standard`` path is a compiled kernel used by both the daemons and the batched lab, so all of them
run the very same arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadrotor import frames
from quadrotor.geodetic import Home, enu_to_geodetic_k, geodetic_to_enu
from quadrotor.jit import borrowing_kernel, inline_kernel

STATE_SOURCES = ("standard", "hil")
# Order of the 12 floats of the standard pair: ATTITUDE (roll, pitch, yaw, rollspeed, pitchspeed, yawspeed) then
# LOCAL_POSITION_NED (x, y, z, vx, vy, vz).
STANDARD_FIELDS = ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed", "x", "y", "z", "vx", "vy", "vz")


@borrowing_kernel
def encode_standard_into(x: np.ndarray, out: np.ndarray) -> None:
    """Paper state (ENU/FLU, Euler rates) -> the 12 float32 values of ATTITUDE + LOCAL_POSITION_NED."""
    roll, pitch, yaw = frames.euler_enu_to_ned(x[0], x[2], x[4])
    p, q, r = frames.body_rates_from_euler_rates(x[0], x[2], x[1], x[3], x[5])
    vals = (roll, pitch, yaw, p, -q, -r, x[8], x[6], -x[10], x[9], x[7], -x[11])
    for i in range(12):
        out[i] = np.float32(vals[i])


@borrowing_kernel
def decode_standard_into(f: np.ndarray, out: np.ndarray) -> None:
    """Inverse of :func:`encode_standard_into` (exact kinematics, float64 arithmetic on the float32 values)."""
    phi, theta, psi = frames.euler_ned_to_enu(f[0], f[1], f[2])
    dphi, dtheta, dpsi = frames.euler_rates_from_body_rates(phi, theta, f[3], -f[4], -f[5])
    out[0] = phi
    out[1] = dphi
    out[2] = theta
    out[3] = dtheta
    out[4] = psi
    out[5] = dpsi
    out[6] = f[7]
    out[7] = f[10]
    out[8] = f[6]
    out[9] = f[9]
    out[10] = -f[8]
    out[11] = -f[11]


@inline_kernel
def measure_standard_into(x: np.ndarray, scratch: np.ndarray, out: np.ndarray) -> None:
    """What the companion decodes from the standard pair for true state ``x`` (non-finite states pass through)."""
    finite = True
    for i in range(12):
        if not np.isfinite(x[i]):
            finite = False
    if not finite:
        for i in range(12):
            out[i] = x[i]
        return
    encode_standard_into(x, scratch)
    decode_standard_into(scratch, out)


def encode_standard(x: np.ndarray) -> dict[str, float]:
    out = np.empty(12)
    encode_standard_into(np.asarray(x, dtype=float), out)
    return dict(zip(STANDARD_FIELDS, out.tolist(), strict=True))


def decode_standard(fields: dict[str, float]) -> np.ndarray:
    f = np.array([fields[k] for k in STANDARD_FIELDS], dtype=float)
    out = np.empty(12)
    decode_standard_into(f, out)
    return out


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


@borrowing_kernel
def encode_hil_into(x: np.ndarray, lat0: float, lon0: float, alt0: float, out: np.ndarray) -> None:
    """The 13 state values of HIL_STATE_QUATERNION (quaternion w, x, y, z and body rates as float32; lat, lon
    in 1e-7 degrees, alt in mm, vx, vy, vz in cm/s as integers held in floats) for the home (lat0, lon0, alt0)."""
    roll, pitch, yaw = frames.euler_enu_to_ned(x[0], x[2], x[4])
    p, q, r = frames.body_rates_from_euler_rates(x[0], x[2], x[1], x[3], x[5])
    qw, qx, qy, qz = frames.quaternion_from_euler(roll, pitch, yaw)
    vals = (qw, qx, qy, qz, p, -q, -r)
    for i in range(7):
        out[i] = np.float32(vals[i])
    lat, lon, alt = enu_to_geodetic_k(x[6], x[8], x[10], lat0, lon0, alt0)
    out[7] = np.round(lat * 1e7)
    out[8] = np.round(lon * 1e7)
    out[9] = np.round(alt * 1000.0)
    vel = (x[9] * 100.0, x[7] * 100.0, -x[11] * 100.0)
    for i in range(3):
        v = np.round(vel[i])
        out[10 + i] = -32768.0 if v < -32768.0 else (32767.0 if v > 32767.0 else v)


def encode_hil(x: np.ndarray, home: Home) -> HilFields:
    out = np.empty(13)
    encode_hil_into(np.asarray(x, dtype=float), home.lat_deg, home.lon_deg, home.alt_m, out)
    v = out.tolist()
    return HilFields((v[0], v[1], v[2], v[3]), v[4], v[5], v[6], int(v[7]), int(v[8]), int(v[9]), int(v[10]),
                     int(v[11]), int(v[12]))


def decode_hil(f: HilFields, home: Home) -> np.ndarray:
    roll, pitch, yaw = frames.euler_from_quaternion(f.attitude_quaternion)
    phi, theta, psi = frames.euler_ned_to_enu(roll, pitch, yaw)
    dphi, dtheta, dpsi = frames.euler_rates_from_body_rates(phi, theta, f.rollspeed, -f.pitchspeed, -f.yawspeed)
    e, n, u = geodetic_to_enu(f.lat * 1e-7, f.lon * 1e-7, f.alt * 1e-3, home)
    return np.array([phi, dphi, theta, dtheta, psi, dpsi, e, f.vy * 0.01, n, f.vx * 0.01, u, -f.vz * 0.01])


def measure(x: np.ndarray, source: str, home: Home) -> np.ndarray:
    """What the companion sees of the true state ``x`` through the MAVLink messages of ``source``."""
    x = np.asarray(x, dtype=float)
    if source == "standard":
        out = np.empty(12)
        measure_standard_into(x, np.empty(12), out)
        return out
    if source == "hil":
        if not np.all(np.isfinite(x)):
            return x.copy()
        return decode_hil(encode_hil(x, home), home)
    raise ValueError(f"state source {source!r} is not known; allowed: {', '.join(STATE_SOURCES)}")


@inline_kernel
def motor_command_scaled_into(w2_cmd: np.ndarray, w2_max_cmd: float, w2_max_plant: float, out: np.ndarray) -> None:
    """The squared speeds the plant applies for a command sent in ``HIL_ACTUATOR_CONTROLS``: normalised by the
    controller's w2_max, carried as float32, clamped to [0, 1] (NaN to 0), scaled back by the plant's (they differ
    when the plant flies another airframe, quadrotor.mismatch). The in-process loops apply it too."""
    for i in range(4):
        v = np.float64(np.float32(w2_cmd[i] / w2_max_cmd))
        if not (0.0 <= v <= 1.0):
            v = 1.0 if v > 1.0 else 0.0
        out[i] = v * w2_max_plant


@borrowing_kernel
def motor_command_into(w2_cmd: np.ndarray, w2_max: float, out: np.ndarray) -> None:
    """:func:`motor_command_scaled_into` with one w2_max for controller and plant."""
    motor_command_scaled_into(w2_cmd, w2_max, w2_max, out)
