"""Controller gains from ``configs/controllers``: Table 4 for CISMC and PID, and the PID readings (readings #6-#8)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadrotor.config_file import read_mapping
from quadrotor.resources import configs_dir

CHANNELS = ("x", "y", "z", "phi", "theta", "psi")
CISMC_KEYS = ("k0", "k1", "K", "mu")


class GainsError(ValueError):
    pass


def _read(path: Path) -> dict:
    return read_mapping(path, "gains", GainsError)


def _number(where: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise GainsError(f"{where} = {v!r} must be a finite number")
    return float(v)


def load_cismc_gains(path: str | Path | None = None) -> np.ndarray:
    """(6, 4) array: rows x, y, z, phi, theta, psi; columns k0, k1, K, mu."""
    p = Path(path) if path else configs_dir() / "controllers" / "cismc.yaml"
    data = _read(p)
    g = np.zeros((6, 4))
    for i, ch in enumerate(CHANNELS):
        row = data.get(ch)
        if not isinstance(row, dict):
            raise GainsError(f"{p}: channel {ch!r} is missing; it needs {', '.join(CISMC_KEYS)}")
        for j, key in enumerate(CISMC_KEYS):
            if key not in row:
                raise GainsError(f"{p}: {ch}.{key} is missing")
            g[i, j] = _number(f"{p}: {ch}.{key}", row[key])
        if g[i, 0] <= 0 or g[i, 1] <= 0:
            raise GainsError(f"{p}: {ch}: k0 = {g[i, 0]:g} and k1 = {g[i, 1]:g} must be > 0 (Hurwitz, Eq. 5)")
        if g[i, 3] <= 0:
            raise GainsError(f"{p}: {ch}.mu = {g[i, 3]:g} must be > 0 (boundary layer, Eq. 6)")
    return g


@dataclass(frozen=True)
class PidGains:
    gains: np.ndarray  # (6, 3): kP, kI, kD per channel, with the preset's angle scale applied to phi, theta
    preset: str
    angle_scale: float
    z_feedforward: bool

    def as_dict(self) -> dict[str, object]:
        return {"preset": self.preset, "angle_scale": self.angle_scale, "z_feedforward": self.z_feedforward,
                "gains": {ch: self.gains[i].tolist() for i, ch in enumerate(CHANNELS)}}


def pid_presets(path: str | Path | None = None) -> list[str]:
    p = Path(path) if path else configs_dir() / "controllers" / "pid.yaml"
    return list(_read(p).get("presets", {}))


def load_pid_gains(preset: str | None = None, path: str | Path | None = None) -> PidGains:
    p = Path(path) if path else configs_dir() / "controllers" / "pid.yaml"
    data = _read(p)
    presets = data.get("presets", {})
    name = preset or data.get("default_preset", "per-degree")
    if name not in presets:
        raise GainsError(f"PID preset {name!r} is not known; allowed: {', '.join(presets)}")
    spec = presets[name]
    table = data.get("table4", {})
    rows: dict[str, list[float]] = {}
    for ch in ("x", "y", "z", "phi", "psi"):
        row = table.get(ch)
        if not isinstance(row, list) or len(row) != 3:
            raise GainsError(f"{p}: table4.{ch} must be three numbers kP, kI, kD")
        rows[ch] = [_number(f"{p}: table4.{ch}", v) for v in row]
    theta = spec.get("theta", "phi")
    if theta == "phi":
        rows["theta"] = list(rows["phi"])
    elif isinstance(theta, list) and len(theta) == 3:
        rows["theta"] = [_number(f"{p}: presets.{name}.theta", v) for v in theta]
    else:
        raise GainsError(f"{p}: presets.{name}.theta = {theta!r}; allowed: 'phi' or three numbers")
    scale = _number(f"{p}: presets.{name}.angle_scale", spec.get("angle_scale", 1.0))
    g = np.array([rows[ch] for ch in CHANNELS])
    g[3:5] *= scale
    return PidGains(g, name, scale, bool(spec.get("z_feedforward", False)))
