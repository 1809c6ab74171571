"""Simulated position sensing: a GPS receiver and the autopilot's fused (EKF) estimate.

A u-blox-class receiver's error is dominated by slowly wandering, metre-level
errors (ionosphere, troposphere, multipath) plus a little white noise. We model
each horizontal axis and the vertical as

    b[k+1] = phi * b[k] + sigma_b * sqrt(1 - phi^2) * w,   phi = exp(-dt / tau)
    error  = b + sigma_w * v,                              w, v ~ N(0, 1)

a first-order Gauss-Markov process (a bounded random walk, stationary std
sigma_b, correlation time tau) plus white noise. Defaults (assumed, typical of
single-frequency GNSS with SBAS off): sigma_b 1.2 m horizontal / 2.0 m vertical,
tau 60 s, sigma_w 0.3 m; velocity noise 0.1 m/s. Fixes come at `rate_hz`
(5 Hz default, ArduPilot's GPS_RATE_MS default 200 ms).

The EKF estimate in GLOBAL_POSITION_INT is the truth plus the same kind of
process with a smaller spread (0.3 m, tau 20 s): ArduPilot's EKF3 fuses the
GPS with the IMU and barometer, so its output is smooth and close to the truth.

Both own no generator: each takes the `numpy.random.Generator` it is given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One fix in local ENU metres (true position + modelled error)."""
    t_s: float
    east_m: float
    north_m: float
    up_m: float
    vel_ned_mps: tuple[float, float, float]
    h_acc_m: float          # the receiver's own 1-sigma horizontal accuracy claim
    v_acc_m: float
    satellites: int


class NormalStream:
    """Standard normal draws of one generator, fetched BLOCK at a time.

    numpy's Generator fills an array draw by draw, so these are the numbers, in the order, that
    drawing each few directly would give - without a numpy call (~2 us) for every three.
    From its first `take` the stream is ahead of what it handed out: every later draw of that
    generator must come through it (draws before the first take are not affected).
    """

    BLOCK = 512

    def __init__(self, rng: np.random.Generator):
        self._rng = rng
        self._buf: list[float] = []
        self._i = 0

    def take(self, k: int) -> list[float]:
        """The next k standard normal draws."""
        i, j = self._i, self._i + k
        if j > len(self._buf):
            self._buf = self._buf[i:] + self._rng.standard_normal(max(self.BLOCK, k)).tolist()
            i, j = 0, k
        self._i = j
        return self._buf[i:j]


class GaussMarkov3:
    """Three independent first-order Gauss-Markov errors (east, north, up), metres.

    Plain floats, not numpy arrays: it runs at 5-10 Hz inside the co-simulation
    loop, where small-array overhead would dominate. normals: the NormalStream of
    `rng` when another user of `rng` draws through it too (default: its own).
    """

    def __init__(self, rng: np.random.Generator, sigma_h_m: float, sigma_v_m: float, tau_s: float,
                 normals: NormalStream | None = None):
        self._normals = NormalStream(rng) if normals is None else normals
        self._sigma = (sigma_h_m, sigma_h_m, sigma_v_m)
        self.tau_s = tau_s
        w = rng.standard_normal(3)
        # Start in the stationary distribution.
        self.bias_m = tuple(s * float(x) for s, x in zip(self._sigma, w))
        self._t_s: float | None = None

    def at(self, t_s: float) -> tuple[float, float, float]:
        """Bias (east, north, up) in m at time t_s (advancing the process from the previous call)."""
        if self._t_s is not None and t_s > self._t_s:
            phi = math.exp(-(t_s - self._t_s) / self.tau_s)
            k = math.sqrt(1.0 - phi * phi)
            w = self._normals.take(3)
            b, s = self.bias_m, self._sigma
            self.bias_m = (phi * b[0] + s[0] * k * w[0], phi * b[1] + s[1] * k * w[1], phi * b[2] + s[2] * k * w[2])
        self._t_s = t_s
        return self.bias_m


class GpsModel:
    """A GPS receiver producing fixes at `rate_hz` from the true ENU state."""

    def __init__(self, rng: np.random.Generator, rate_hz: float = 5.0, sigma_h_m: float = 1.2,
                 sigma_v_m: float = 2.0, tau_s: float = 60.0, white_m: float = 0.3,
                 vel_noise_mps: float = 0.1, satellites: int = 12):
        if rate_hz <= 0:
            raise ValueError("GPS rate must be > 0 Hz")
        self.period_s = 1.0 / rate_hz
        self._normals = NormalStream(rng)  # the bias and the white noise draw from one stream
        self._bias = GaussMarkov3(rng, sigma_h_m, sigma_v_m, tau_s, self._normals)
        self._white_m = white_m
        self._vel_noise_mps = vel_noise_mps
        self._h_acc_m = math.hypot(sigma_h_m, white_m)
        self._v_acc_m = math.hypot(sigma_v_m, white_m)
        self._satellites = satellites
        self.next_fix_s = 0.0

    def due(self, t_s: float) -> bool:
        return t_s + 1e-6 >= self.next_fix_s

    def fix(self, t_s: float, east_m: float, north_m: float, up_m: float,
            vel_ned_mps: tuple[float, float, float]) -> GpsFix:
        """A fix of the true position (m, ENU) and velocity (m/s, NED) at t_s; schedules the next."""
        nxt = self.next_fix_s + self.period_s
        self.next_fix_s = nxt if nxt > t_s + 1e-6 else t_s + self.period_s
        b = self._bias.at(t_s)
        z = self._normals.take(6)   # 3 position (white) + 3 velocity noises
        w, v = self._white_m, self._vel_noise_mps
        vel = (vel_ned_mps[0] + v * z[3], vel_ned_mps[1] + v * z[4], vel_ned_mps[2] + v * z[5])
        return GpsFix(t_s, east_m + b[0] + w * z[0], north_m + b[1] + w * z[1], up_m + b[2] + w * z[2], vel,
                      self._h_acc_m, self._v_acc_m, self._satellites)


class EkfPositionModel:
    """The autopilot's fused position: truth + small smooth error (m, ENU)."""

    def __init__(self, rng: np.random.Generator, sigma_h_m: float = 0.3, sigma_v_m: float = 0.5, tau_s: float = 20.0):
        self._bias = GaussMarkov3(rng, sigma_h_m, sigma_v_m, tau_s)

    def estimate(self, t_s: float, east_m: float, north_m: float, up_m: float) -> tuple[float, float, float]:
        b = self._bias.at(t_s)
        return east_m + b[0], north_m + b[1], up_m + b[2]
