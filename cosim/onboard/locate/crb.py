"""The Cramér-Rao bound on locating a phone from the frames heard.

For RSSI y_i = P0 - 10 n log10 d_i(x) + S(r_i) + F_i with the shadowing S a
Gaussian field of covariance sigma_s^2 exp(-|r_i - r_j| / d_c) and F white, y
is Gaussian with mean mu(theta), theta = (east, north, P0, n), and a covariance
C that does not depend on theta, so the Fisher information is J' C^-1 J with
J = d mu / d theta (Kay, Fundamentals of Statistical Signal Processing I,
section 3.9). The bound on the position is the east-north block of its
inverse; its root trace is the RMS error no unbiased estimator using these
frames can beat. It counts the frames heard only: silence carries
information too, so a locator that uses it can come in under it.
"""

from __future__ import annotations

import math

import numpy as np

TEN_OVER_LN10 = 10.0 / math.log(10.0)


def crb_rms_m(phone_en, rx_enu: np.ndarray, exponent: float, shadowing_sigma_db: float, decorrelation_m: float,
              white_var_db2: float, phone_height_m: float = 1.5) -> float:
    """Root of the trace of the position bound (m) at the true phone position, from frames heard at
    rx_enu (N, 3); inf with fewer than four frames (four unknowns) or a singular geometry."""
    rx = np.asarray(rx_enu, float).reshape(-1, 3)
    if len(rx) < 4:
        return math.inf
    dx, dy = phone_en[0] - rx[:, 0], phone_en[1] - rx[:, 1]
    d2 = np.maximum(dx * dx + dy * dy + (rx[:, 2] - phone_height_m) ** 2, 1.0)
    J = np.column_stack([-exponent * TEN_OVER_LN10 * dx / d2, -exponent * TEN_OVER_LN10 * dy / d2,
                         np.ones(len(rx)), -5.0 * np.log10(d2)])
    h = np.hypot(rx[:, None, 0] - rx[None, :, 0], rx[:, None, 1] - rx[None, :, 1])
    C = shadowing_sigma_db**2 * np.exp(-h / max(decorrelation_m, 1e-9)) + white_var_db2 * np.eye(len(rx))
    fim = J.T @ np.linalg.solve(C, J)
    # A geometry that cannot separate the unknowns (all frames at one range: P0 and n trade
    # off exactly) has a singular information matrix; rounding decides whether inv() notices.
    if np.linalg.cond(fim) > 1e12:
        return math.inf
    bound = np.linalg.inv(fim)[:2, :2]
    tr = float(np.trace(bound))
    return math.sqrt(tr) if tr > 0 and math.isfinite(tr) else math.inf
