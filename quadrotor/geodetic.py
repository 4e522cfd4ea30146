"""Local ENU <-> geodetic (WGS-84) about a home point, exactly (through ECEF), for mission items.

The default home is PX4 SITL's (Zurich, 47.397742 N, 8.545594 E, 488 m AMSL), so a stock ground station shows
the vehicle where it expects a simulated PX4 to be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadrotor.jit import borrowing_kernel

_A = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


@dataclass(frozen=True)
class Home:
    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 < self.lat_deg < 90.0):
            raise ValueError(f"home latitude {self.lat_deg!r} is out of range; allowed (-90, 90) degrees")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"home longitude {self.lon_deg!r} is out of range; allowed [-180, 180] degrees")
        if not (math.isfinite(self.alt_m) and -500.0 <= self.alt_m <= 10000.0):
            raise ValueError(f"home altitude {self.alt_m!r} is out of range; allowed [-500, 10000] m")

    @classmethod
    def parse(cls, text: str) -> Home:
        """``LAT,LON,ALT`` as on the command line."""
        parts = text.split(",")
        if len(parts) != 3:
            raise ValueError(f"home {text!r} must be LAT,LON,ALT (degrees, degrees, metres AMSL)")
        try:
            lat, lon, alt = (float(p) for p in parts)
        except ValueError:
            raise ValueError(f"home {text!r} must be three numbers LAT,LON,ALT") from None
        return cls(lat, lon, alt)


@borrowing_kernel
def _ecef(lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    sl, cl = math.sin(lat), math.cos(lat)
    n = _A / math.sqrt(1.0 - _E2 * sl * sl)
    return ((n + alt) * cl * math.cos(lon), (n + alt) * cl * math.sin(lon), (n * (1.0 - _E2) + alt) * sl)


def enu_to_geodetic(e: float, n: float, u: float, home: Home) -> tuple[float, float, float]:
    """ENU metres about ``home`` -> (lat deg, lon deg, alt m AMSL)."""
    return enu_to_geodetic_k(e, n, u, home.lat_deg, home.lon_deg, home.alt_m)


@borrowing_kernel
def enu_to_geodetic_k(e: float, n: float, u: float, lat0_deg: float, lon0_deg: float,
                      alt0_m: float) -> tuple[float, float, float]:
    lat0, lon0 = math.radians(lat0_deg), math.radians(lon0_deg)
    x0, y0, z0 = _ecef(lat0, lon0, alt0_m)
    sl, cl, so, co = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
    x = x0 - so * e - sl * co * n + cl * co * u
    y = y0 + co * e - sl * so * n + cl * so * u
    z = z0 + cl * n + sl * u
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - _E2))
    for _ in range(6):  # converges to round-off in 3-4 iterations near the surface
        s = math.sin(lat)
        nn = _A / math.sqrt(1.0 - _E2 * s * s)
        alt = p / math.cos(lat) - nn
        lat = math.atan2(z, p * (1.0 - _E2 * nn / (nn + alt)))
    s = math.sin(lat)
    nn = _A / math.sqrt(1.0 - _E2 * s * s)
    alt = p / math.cos(lat) - nn
    return math.degrees(lat), math.degrees(lon), alt


def geodetic_to_enu(lat_deg: float, lon_deg: float, alt_m: float, home: Home) -> tuple[float, float, float]:
    lat0, lon0 = math.radians(home.lat_deg), math.radians(home.lon_deg)
    x0, y0, z0 = _ecef(lat0, lon0, home.alt_m)
    x, y, z = _ecef(math.radians(lat_deg), math.radians(lon_deg), alt_m)
    dx, dy, dz = x - x0, y - y0, z - z0
    sl, cl, so, co = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
    e = -so * dx + co * dy
    n = -sl * co * dx - sl * so * dy + cl * dz
    u = cl * co * dx + cl * so * dy + sl * dz
    return e, n, u
