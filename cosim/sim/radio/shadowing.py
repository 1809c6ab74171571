"""Spatially correlated log-normal shadowing: a fixed random field per device.

Gudmundson's model (Electronics Letters 27(23), 1991): shadowing in dB is a
zero-mean Gaussian field with exponential autocorrelation
    R(h) = sigma^2 * exp(-h / d_c)                     (h: separation, d_c: decorrelation distance)
so the correlation at h = d_c is 1/e.

We synthesise it as a sum of sinusoids (spectral method, Shinozuka & Deodatis
1991): f(x) = sigma * sqrt(2/M) * sum_i cos(k_i . x + phi_i), with wave vectors
k_i drawn from the field's spectral density and phases uniform. For R above in
2-D the spectral density is S(k) = 2 pi d_c^2 / (1 + d_c^2 |k|^2)^(3/2), whose
radial law has the closed-form CDF F(k) = 1 - 1/sqrt(1 + d_c^2 k^2), hence
    k = sqrt(1/(1-u)^2 - 1) / d_c,  u ~ U(0,1).
We stratify u over M quantile bins to cut the Monte-Carlo error of the realised
correlation. Why this and not a grid + FFT: it is evaluated exactly at any
point (the drone may fly outside the area), needs no interpolation (bilinear
interpolation of a grid lowers the variance between nodes), and costs
O(N*M) for N points, a few ms for a flight. The spatial variance of every
realisation is exactly sigma^2.
"""

from __future__ import annotations

import numpy as np

DEFAULT_N_SINUSOIDS = 512


class ShadowingField:
    """One device's shadowing map over the receiver's ground position.

    sigma_db: standard deviation (dB); decorrelation_m: d_c (m); rng: draws the
    field once at construction; n_sinusoids: M.
    """

    def __init__(self, sigma_db: float, decorrelation_m: float, rng: np.random.Generator, n_sinusoids: int = DEFAULT_N_SINUSOIDS):
        self.sigma_db = float(sigma_db)
        self.decorrelation_m = float(decorrelation_m)
        m = int(n_sinusoids)
        u = (np.arange(m) + rng.random(m)) / m  # stratified quantiles of the radial CDF
        u = np.minimum(u, 1.0 - 1e-12)
        k = np.sqrt(1.0 / (1.0 - u) ** 2 - 1.0) / self.decorrelation_m  # rad/m
        theta = rng.uniform(0.0, 2.0 * np.pi, m)
        # float32 phases: twice as fast, and |k.x| < 1e4 rad keeps the error below 1e-3 rad
        self._k = np.stack((k * np.cos(theta), k * np.sin(theta))).astype(np.float32)  # (2, M) rad/m
        self._phi = rng.uniform(0.0, 2.0 * np.pi, m).astype(np.float32)  # (M,)
        self._amp = self.sigma_db * np.sqrt(2.0 / m)

    def __call__(self, en_m: np.ndarray) -> np.ndarray:
        """Shadowing (dB) at ground points en_m (N, 2) m -> (N,)."""
        en = np.asarray(en_m, dtype=float).reshape(-1, 2)
        if self.sigma_db == 0.0 or en.shape[0] == 0:
            return np.zeros(en.shape[0])
        out = np.empty(en.shape[0])
        step = 8192  # chunk so the (chunk, M) phase matrix stays small
        for i in range(0, en.shape[0], step):
            phase = en[i : i + step].astype(np.float32) @ self._k + self._phi
            out[i : i + step] = self._amp * np.cos(phase).sum(axis=1, dtype=np.float64)
        return out
