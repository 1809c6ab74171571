"""What the onboard side believes about the radio: the channel, and its own sniffer.

These are the companion computer's configuration (a field team calibrates them
with `tools/fit_channel.py` on a survey, or takes the defaults), never read
from the simulation. The model, for a frame heard from a phone at ground
position x by the drone at r (ENU metres):

    RSSI = P0 - 10 n log10(d) + S(r) + F,     d = |(r, up) - (x, phone_height)|

P0 (the level at 1 m: the phone's EIRP minus the 1 m loss) and the exponent n
are unknown, with Gaussian priors; S is the shadowing, a zero-mean Gaussian
field over the drone's ground position with exponential covariance
shadowing_sigma^2 exp(-h / decorrelation_m) (Gudmundson 1991); F is white
(fast fading plus the whole-dBm quantisation, 1/12 dB^2).

The sniffer decodes a frame of received power P with probability
Phi((P - centre) / sd): 10 % at sensitivity_dbm, 90 % at sensitivity_dbm +
detect_width_db, the probit reading of a datasheet's "sensitivity" and the
steep frame-error curve around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.errors import UserError

Z90 = 1.2815515655446004  # Phi^-1(0.9)


@dataclass(frozen=True)
class RadioModel:
    """The onboard channel and sniffer beliefs (dB, dBm, m). Defaults: a phone of
    EIRP 10-20 dBm at 2.4 GHz (free-space loss at 1 m 40 dB), near line-of-sight
    air-to-ground paths (n 2-3), suburban shadowing (Gudmundson: 4-8 dB over tens
    of metres), a -90 dBm sniffer."""

    p0_mean_db: float = -25.0
    p0_sd_db: float = 8.0
    exponent_mean: float = 2.5
    exponent_sd: float = 0.5
    shadowing_sigma_db: float = 5.0
    decorrelation_m: float = 50.0
    fading_sigma_db: float = 2.0
    sensitivity_dbm: float = -90.0
    detect_width_db: float = 3.0
    phone_height_m: float = 1.5

    def __post_init__(self):
        for key, lo, hi in (("p0_sd_db", 0.1, 40.0), ("exponent_mean", 1.0, 6.0), ("exponent_sd", 0.01, 3.0),
                            ("shadowing_sigma_db", 0.0, 20.0), ("decorrelation_m", 0.01, 10000.0),
                            ("fading_sigma_db", 0.0, 20.0), ("detect_width_db", 0.1, 20.0),
                            ("phone_height_m", 0.0, 50.0), ("p0_mean_db", -120.0, 40.0),
                            ("sensitivity_dbm", -130.0, -30.0)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise UserError(f"planner.radio.{key} must be a number in [{lo:g}, {hi:g}], got {v!r}")

    @property
    def nugget_var(self) -> float:
        """Variance of what is white per frame: fast fading and whole-dBm rounding (dB^2)."""
        return self.fading_sigma_db**2 + 1.0 / 12.0

    @property
    def detect_centre_dbm(self) -> float:
        return self.sensitivity_dbm + 0.5 * self.detect_width_db

    @property
    def detect_sd_db(self) -> float:
        return self.detect_width_db / (2.0 * Z90)

    @property
    def miss_sd_db(self) -> float:
        """Spread of a single frame's detection given the mean power: the curve and the fading."""
        return math.hypot(self.detect_sd_db, self.fading_sigma_db)

    def shadow_cov(self, h_m) -> np.ndarray:
        """Shadowing covariance at ground separation h_m (dB^2)."""
        return self.shadowing_sigma_db**2 * np.exp(-np.asarray(h_m, float) / self.decorrelation_m)

    def log_distance(self, dx_m, dy_m, dup_m) -> np.ndarray:
        """10 log10(d) for the 3-D offsets (d clamped to 1 m, as the path-loss law's reference)."""
        d2 = np.square(dx_m) + np.square(dy_m) + np.square(dup_m)
        return 5.0 * np.log10(np.maximum(d2, 1.0))
