"""Geomagnetic main field: IGRF-13 spherical-harmonic synthesis to degree 8.

A HIL magnetometer must point where the real one would, so PX4's EKF (and the
declination it looks up in its own WMM table) agrees with it. Accuracy, measured
against WMM-2020 on PX4's 10-degree grid (tests/test_hil_sensors.py): within
0.41 deg of declination and 0.3 deg of inclination at every tested node, where
a degree-1 tilted dipole is off by up to 19 deg (18 deg at 50N 10E). The real
field adds crustal anomalies (degrees 14+) of about 0.5 deg locally, which no
global model has; docs/hil.md says so.

Coefficients: IGRF-13 (Alken et al. 2021, Earth Planets Space 73:49), epoch
2020.0 main field g, h (nT) and the 2020-2025 secular variation (nT/yr), Schmidt
semi-normalised, to degree 8. `decimal_year` is an explicit argument - never the
wall clock - so a run is reproducible; the IGRF-13 prediction is valid to 2025.0
and extrapolated beyond (about 10-20 nT/yr of extra error).

Frames: the synthesis is geocentric (X north, Y east, Z down on the sphere),
then rotated by the geodetic-geocentric latitude difference into local
geodetic NED, which is the frame of cosim's ENU/NED conversions.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from cosim.geo import geodetic_to_ecef

REFERENCE_RADIUS_M = 6371200.0  # IGRF reference sphere
EPOCH = 2020.0
NMAX = 8

# g/h in IGRF file order: g10 g11 h11 g20 g21 h21 g22 h22 g30 ... (nT), epoch 2020.0.
_MAIN_2020 = """
-29404.8 -1450.9 4652.5 -2499.6 2982.0 -2991.6 1677.0 -734.6 1363.2 -2381.2 -82.1 1236.2
241.9 525.7 -543.4 903.0 809.5 281.9 86.3 -158.4 -309.4 199.7 48.0 -349.7
-234.3 363.2 47.7 187.8 208.3 -140.7 -121.2 -151.2 32.3 13.5 98.9 66.0
65.5 -19.1 72.9 25.1 -121.5 52.8 -36.2 -64.5 13.5 8.9 -64.7 68.1
80.6 -76.7 -51.5 -8.2 -16.9 56.5 2.2 15.8 23.5 6.4 -2.2 -7.2
-27.2 9.8 -1.8 23.7 9.7 8.4 -17.6 -15.3 -0.5 12.8 -21.1 -11.7
15.3 14.9 13.7 3.6 -16.5 -6.9 -0.3 2.8
"""
# Secular variation 2020-2025 (nT/yr), same order.
_SV_2020 = """
5.7 7.4 -25.9 -11.0 -7.0 -30.2 -2.1 -22.4 2.2 -5.9 6.0 3.1
-1.1 -12.0 0.5 -1.2 -1.6 -0.1 -5.9 6.5 5.2 3.6 -5.1 -5.0
-0.3 0.5 0.0 -0.6 2.5 0.2 -0.6 1.3 3.0 0.9 0.3 -0.5
-0.3 0.0 0.4 -1.6 1.3 -1.3 -1.4 0.8 0.0 0.0 0.9 1.0
-0.1 -0.2 0.6 0.0 0.6 0.7 -0.8 0.1 -0.2 -0.5 -1.1 -0.8
0.1 0.8 0.3 0.0 0.1 -0.2 -0.1 0.6 0.4 -0.2 -0.1 0.5
0.4 -0.3 0.3 -0.4 -0.1 0.5 0.4 0.0
"""


def _unpack(text: str) -> tuple[np.ndarray, np.ndarray]:
    """IGRF flat order -> g[n, m], h[n, m] arrays of shape (NMAX+1, NMAX+1)."""
    values = [float(v) for v in text.split()]
    if len(values) != NMAX * (NMAX + 2):
        raise AssertionError(f"IGRF table has {len(values)} values, expected {NMAX * (NMAX + 2)}")
    g = np.zeros((NMAX + 1, NMAX + 1))
    h = np.zeros((NMAX + 1, NMAX + 1))
    it = iter(values)
    for n in range(1, NMAX + 1):
        g[n, 0] = next(it)
        for m in range(1, n + 1):
            g[n, m] = next(it)
            h[n, m] = next(it)
    return g, h


@lru_cache(maxsize=1)
def _tables():
    g0, h0 = _unpack(_MAIN_2020)
    gs, hs = _unpack(_SV_2020)
    return g0, h0, gs, hs


def coefficients(decimal_year: float, nmax: int = NMAX) -> tuple[np.ndarray, np.ndarray]:
    """Gauss coefficients g, h (nT) at `decimal_year`, truncated at degree `nmax`.

    g(t) = g(2020) + (t - 2020) * dg/dt (the IGRF linear secular-variation model).
    """
    if not 1 <= nmax <= NMAX:
        raise ValueError(f"nmax must be 1..{NMAX}, got {nmax}")
    g0, h0, gs, hs = _tables()
    dt = float(decimal_year) - EPOCH
    g = g0 + dt * gs
    h = h0 + dt * hs
    g[nmax + 1:, :] = 0.0
    h[nmax + 1:, :] = 0.0
    return g, h


def _schmidt_legendre(theta_rad: float, nmax: int) -> tuple[np.ndarray, np.ndarray]:
    """Schmidt semi-normalised P_n^m(cos theta) and dP_n^m/dtheta, shape (nmax+1, nmax+1).

    Standard recursions (e.g. Langel 1987, Geomagnetism vol. 1, ch. 4):
      P_n^n = sqrt((2n-1)/(2n)) sin(theta) P_{n-1}^{n-1}       (n >= 2; P_1^1 = sin theta)
      P_n^m = [(2n-1) cos(theta) P_{n-1}^m - sqrt((n-1)^2 - m^2) P_{n-2}^m] / sqrt(n^2 - m^2)
    and their theta-derivatives by the product rule.
    """
    ct, st = math.cos(theta_rad), math.sin(theta_rad)
    p = np.zeros((nmax + 1, nmax + 1))
    dp = np.zeros((nmax + 1, nmax + 1))
    p[0, 0] = 1.0
    for n in range(1, nmax + 1):
        k = 1.0 if n == 1 else math.sqrt((2.0 * n - 1.0) / (2.0 * n))
        p[n, n] = k * st * p[n - 1, n - 1]
        dp[n, n] = k * (ct * p[n - 1, n - 1] + st * dp[n - 1, n - 1])
        for m in range(n):
            a = math.sqrt(n * n - m * m)
            b = math.sqrt((n - 1) ** 2 - m * m) if n - 1 >= m else 0.0
            p2 = p[n - 2, m] if n >= 2 else 0.0
            dp2 = dp[n - 2, m] if n >= 2 else 0.0
            p[n, m] = ((2 * n - 1) * ct * p[n - 1, m] - b * p2) / a
            dp[n, m] = ((2 * n - 1) * (ct * dp[n - 1, m] - st * p[n - 1, m]) - b * dp2) / a
    return p, dp


def field_ned_nt(lat_deg: float, lon_deg: float, alt_m: float, decimal_year: float = 2025.0,
                 nmax: int = NMAX) -> np.ndarray:
    """Main geomagnetic field at a geodetic point, local NED, nT; shape (3,).

    lat/lon in degrees, alt_m above the WGS-84 ellipsoid.
    """
    x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
    r = math.sqrt(x * x + y * y + z * z)
    lat_c = math.atan2(z, math.hypot(x, y))  # geocentric latitude
    theta = math.pi / 2.0 - lat_c  # geocentric colatitude
    phi = math.radians(lon_deg)
    g, h = coefficients(decimal_year, nmax)
    p, dp = _schmidt_legendre(theta, nmax)
    st = max(math.sin(theta), 1e-12)  # the poles are outside any scenario area
    bx = by = bz = 0.0
    for n in range(1, nmax + 1):
        ratio = (REFERENCE_RADIUS_M / r) ** (n + 2)
        for m in range(n + 1):
            cm, sm = math.cos(m * phi), math.sin(m * phi)
            gh = g[n, m] * cm + h[n, m] * sm
            # X = -B_theta = (1/r) dV/dtheta ; Y = B_phi ; Z = -B_r  (V: scalar potential)
            bx += ratio * gh * dp[n, m]
            by += ratio * m * (g[n, m] * sm - h[n, m] * cm) * p[n, m] / st
            bz -= ratio * (n + 1) * gh * p[n, m]
    # Geocentric -> geodetic local frame: rotate north/down by delta = lat_d - lat_c.
    delta = math.radians(lat_deg) - lat_c
    cd, sd = math.cos(delta), math.sin(delta)
    return np.array([bx * cd + bz * sd, by, bz * cd - bx * sd])


def declination_deg(field_ned) -> float:
    """Angle from true north to magnetic north, degrees, + east."""
    return math.degrees(math.atan2(field_ned[1], field_ned[0]))


def inclination_deg(field_ned) -> float:
    """Dip angle below the horizontal, degrees, + down (northern hemisphere)."""
    return math.degrees(math.atan2(field_ned[2], math.hypot(field_ned[0], field_ned[1])))
