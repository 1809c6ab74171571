"""Local east-north-up frame <-> WGS-84 latitude, longitude, altitude.

The one place where geodetic coordinates are converted. The local frame is a
tangent plane at the scenario's origin (lat0, lon0, alt0): x east, y north,
z up, metres. The conversion goes through ECEF, so it is exact (not a flat-earth
approximation) and round-trips to well under a millimetre over tens of km.

Both worlds use it: the simulation to place the aircraft, the onboard side to
turn GLOBAL_POSITION_INT into local metres. It depends on numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

_A = 6378137.0  # WGS-84 semi-major axis, m
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)  # first eccentricity squared


def geodetic_to_ecef(lat_deg, lon_deg, alt_m):
    """(lat, lon in degrees, height above the ellipsoid in m) -> ECEF (x, y, z) in m."""
    lat = np.radians(lat_deg)
    lon = np.radians(lon_deg)
    s = np.sin(lat)
    n = _A / np.sqrt(1.0 - _E2 * s * s)  # prime-vertical radius of curvature
    x = (n + alt_m) * np.cos(lat) * np.cos(lon)
    y = (n + alt_m) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - _E2) + alt_m) * s
    return x, y, z


def ecef_to_geodetic(x, y, z):
    """ECEF (m) -> (lat deg, lon deg, alt m), Bowring's method with two refinements."""
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - _E2))
    for _ in range(3):
        s = np.sin(lat)
        n = _A / np.sqrt(1.0 - _E2 * s * s)
        alt = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1.0 - _E2 * n / (n + alt)))
    s = np.sin(lat)
    n = _A / np.sqrt(1.0 - _E2 * s * s)
    alt = p / np.cos(lat) - n
    return np.degrees(lat), np.degrees(lon), alt


_MEAN_EARTH_RADIUS_M = 6371008.8


def great_circle_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Distance over the ground between two points (haversine on the mean sphere), m.
    For telling a user how far apart two places are, not for the local frame."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dp, dl = p2 - p1, math.radians(lon2_deg - lon1_deg)
    h = math.sin(dp / 2.0) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2.0) ** 2
    return 2.0 * _MEAN_EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(h)))


@dataclass(frozen=True)
class GeoOrigin:
    """Origin of the local ENU frame: the area's south-west corner, on the ground."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0  # ground height above the ellipsoid at the origin

    def __post_init__(self):
        if not (-90.0 < self.lat_deg < 90.0) or not (-180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"origin ({self.lat_deg}, {self.lon_deg}) is not a valid latitude/longitude")

    @cached_property
    def _ecef0(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in geodetic_to_ecef(self.lat_deg, self.lon_deg, self.alt_m))

    @cached_property
    def _rot(self) -> np.ndarray:
        return self._rotation()

    @cached_property
    def _rot_rows(self) -> tuple:
        return tuple(tuple(row) for row in self._rot.tolist())

    def _rotation(self):
        lat = np.radians(self.lat_deg)
        lon = np.radians(self.lon_deg)
        sl, cl = np.sin(lat), np.cos(lat)
        so, co = np.sin(lon), np.cos(lon)
        # Rows: east, north, up unit vectors expressed in ECEF.
        return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])

    def to_enu(self, lat_deg, lon_deg, alt_m):
        """Geodetic -> local (east, north, up) in m. Scalars or arrays of one shape."""
        x0, y0, z0 = self._ecef0
        if all(isinstance(v, (int, float)) for v in (lat_deg, lon_deg, alt_m)):
            return self._to_enu_scalar(lat_deg, lon_deg, alt_m, x0, y0, z0)
        x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        d = np.stack(np.broadcast_arrays(np.subtract(x, x0), np.subtract(y, y0), np.subtract(z, z0)))
        e, n, u = np.tensordot(self._rot, d, axes=1)
        if np.ndim(e) == 0:
            return float(e), float(n), float(u)
        return e, n, u

    def _to_enu_scalar(self, lat_deg, lon_deg, alt_m, x0, y0, z0):
        # The telemetry path converts one fix at a time: plain floats are ~20x faster than numpy here.
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        s, c = math.sin(lat), math.cos(lat)
        n_rad = _A / math.sqrt(1.0 - _E2 * s * s)
        dx = (n_rad + alt_m) * c * math.cos(lon) - x0
        dy = (n_rad + alt_m) * c * math.sin(lon) - y0
        dz = (n_rad * (1.0 - _E2) + alt_m) * s - z0
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._rot_rows
        return (r00 * dx + r01 * dy + r02 * dz, r10 * dx + r11 * dy + r12 * dz, r20 * dx + r21 * dy + r22 * dz)

    def to_geodetic(self, east_m, north_m, up_m):
        """Local (east, north, up) in m -> (lat deg, lon deg, alt m above the ellipsoid)."""
        enu = np.stack(np.broadcast_arrays(np.asarray(east_m, float), np.asarray(north_m, float), np.asarray(up_m, float)))
        dx, dy, dz = np.tensordot(self._rot.T, enu, axes=1)
        x0, y0, z0 = self._ecef0
        lat, lon, alt = ecef_to_geodetic(x0 + dx, y0 + dy, z0 + dz)
        if np.ndim(lat) == 0:
            return float(lat), float(lon), float(alt)
        return lat, lon, alt
