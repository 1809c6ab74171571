"""Gaussian-process regression of RSSI over the area, exactly as in the paper.

Model (paper, Eq. meas_model and the kernel below it):

    y = f(x) + eps,  eps ~ N(0, sigma^2),  f ~ GP(0, k),
    k(x, x') = sigma_f^2 * exp(-|x - x'|^2 / l^2)          # NOTE: l^2, not 2 l^2

Positions x are local ENU metres (east, north); the length-scale used here is in
metres (`Hyper.lengthscale_m`). The paper's l = 0.2 is for the area scaled to the
unit square: `Hyper.from_scaled(0.2, ..., area_side_m=1000)` gives 200 m. For a
non-square area we scale by the *longer* side so the kernel stays isotropic (path
loss is isotropic); for the paper's square area both readings agree.

Centring (the paper's "zero mean"): RSSI in dBm is far from zero, so the GP is
fitted to y - c. `prior_mean_dbm=None` (default) uses c = the running mean of the
data heard so far; a float uses that fixed level (e.g. the sensitivity floor).
Consequences: far from data the posterior mean reverts to c. With the running
mean, unexplored ground looks "average", so EI explores it through sigma alone;
with c = the floor, unexplored ground looks weak and EI exploits harder. The
argmax of the mean (the estimate) lies at the data's peak either way, but c
shifts where the mean falls back, so it can move the argmax when data are few.
Because L (the Cholesky factor) does not depend on y, changing c costs one
O(n^2) re-solve, so the incremental update stays O(n^2).

Jitter policy (no Cholesky failure, ever): the diagonal is sigma^2 + jitter with
jitter = JITTER_REL * sigma_f^2. With sigma > 0 the matrix K + sigma^2 I is
positive definite for any positions, repeated ones included; its smallest
eigenvalue is >= sigma^2. If round-off still makes a new pivot
l22^2 = k** + sigma^2 - |l12|^2 fall below jitter (only when sigma is tiny
relative to sigma_f and positions repeat), the pivot is clamped to jitter and
`jitter_events` is incremented; a batch factorisation that fails retries with
jitter x10 up to 6 times. The ML fit bounds sigma >= 1e-3 sigma_f.

References: Rasmussen & Williams (2006), GPML, Alg. 2.1 (prediction, LML) and
Eq. 5.9 (LML gradient).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg import blas, cho_solve, cholesky, solve_triangular
from scipy.optimize import minimize
from scipy.spatial.distance import cdist

JITTER_REL = 1e-10  # added to the diagonal, relative to sigma_f^2
_LOG_2PI = np.log(2.0 * np.pi)


@dataclass(frozen=True)
class Hyper:
    """GP hyper-parameters. lengthscale_m: l (m); sigma_noise: sigma (dB); sigma_f: sigma_f (dB)."""

    lengthscale_m: float
    sigma_noise: float
    sigma_f: float

    def __post_init__(self):
        for name in ("lengthscale_m", "sigma_noise", "sigma_f"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"GP hyper-parameter {name} must be finite and > 0, got {v!r}")

    @classmethod
    def from_scaled(cls, lengthscale: float, sigma_noise: float, sigma_f: float, area_side_m: float) -> "Hyper":
        """The paper's convention: l for the area scaled to the unit square (longer side = 1)."""
        return cls(lengthscale * area_side_m, sigma_noise, sigma_f)

    def as_log(self) -> np.ndarray:
        """(3,) log(l_m), log(sigma), log(sigma_f): the optimiser's coordinates."""
        return np.log([self.lengthscale_m, self.sigma_noise, self.sigma_f])

    @classmethod
    def from_log(cls, theta: np.ndarray) -> "Hyper":
        l, s, sf = np.exp(np.asarray(theta, float))
        return cls(float(l), float(s), float(sf))


# Paper's values (real_experiment.tex): l = 0.2 scaled, sigma = 4.47 dB, sigma_f = 3.32 dB.
PAPER_LENGTHSCALE_SCALED = 0.2
PAPER_SIGMA_NOISE = 4.47
PAPER_SIGMA_F = 3.32


class Posterior(NamedTuple):
    """The one posterior type: mean (m,) in dBm, var (m,) in dB^2 (of f, or of y if noise included)."""

    mean: np.ndarray
    var: np.ndarray

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var)


# ---------------------------------------------------------------- pure maths


def sq_dists(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances. a (n,2), b (m,2) in m -> (n,m) in m^2 (exact differences, >= 0)."""
    return cdist(a, b, "sqeuclidean")


def se_kernel(a: np.ndarray, b: np.ndarray, lengthscale_m: float, sigma_f: float) -> np.ndarray:
    """k(a, b) = sigma_f^2 exp(-|a-b|^2 / l^2). a (n,2), b (m,2) -> (n,m) in dB^2."""
    d = sq_dists(a, b)
    d *= -1.0 / (lengthscale_m * lengthscale_m)
    np.exp(d, out=d)
    d *= sigma_f * sigma_f
    return d


def noisy_cholesky(x: np.ndarray, hyper: Hyper) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor of K + (sigma^2 + jitter) I for x (n,2). Returns (L (n,n), jitter used)."""
    K = se_kernel(x, x, hyper.lengthscale_m, hyper.sigma_f)
    jitter = JITTER_REL * hyper.sigma_f**2
    diag = np.arange(len(x))
    for _ in range(7):
        Kj = K.copy()
        Kj[diag, diag] += hyper.sigma_noise**2 + jitter
        try:
            return cholesky(Kj, lower=True, check_finite=False), jitter
        except np.linalg.LinAlgError:
            jitter *= 10.0
    raise np.linalg.LinAlgError("K + sigma^2 I not positive definite even with jitter; positions not finite?")


def cholesky_append(L: np.ndarray, k_new: np.ndarray, k_self: float, floor: float) -> tuple[np.ndarray, bool]:
    """Grow the Cholesky factor by one row in O(n^2).

    L (n,n) lower factor of A; k_new (n,) = A[:n, n]; k_self = A[n, n]. Returns the
    (n+1,n+1) factor and whether the pivot had to be clamped to `floor`.
        [A   k ]   [L   0 ] [L^T l12]
        [k^T a ] = [l12 l22] [0   l22],  l12 = L^-1 k,  l22 = sqrt(a - l12.l12)
    """
    n = L.shape[0]
    l12 = solve_triangular(L, k_new, lower=True, check_finite=False) if n else np.empty(0)
    piv = k_self - float(l12 @ l12)
    clamped = piv < floor
    out = np.zeros((n + 1, n + 1))
    out[:n, :n] = L
    out[n, :n] = l12
    out[n, n] = np.sqrt(max(piv, floor))
    return out, bool(clamped)


def predict(L: np.ndarray, alpha: np.ndarray, x: np.ndarray, points: np.ndarray, hyper: Hyper) -> Posterior:
    """Predictive mean (centred) and latent variance at points (m,2), GPML Alg. 2.1.

    L (n,n) factor of K + sigma^2 I, alpha (n,) = (K + sigma^2 I)^-1 (y - c), x (n,2).
    """
    sf2 = hyper.sigma_f**2
    if len(x) == 0:
        return Posterior(np.zeros(len(points)), np.full(len(points), sf2))
    ks = se_kernel(x, points, hyper.lengthscale_m, hyper.sigma_f)  # (n,m)
    mean = ks.T @ alpha  # Eq. (GPmean): k*^T (K + sigma^2 I)^-1 y
    v = solve_triangular(L, ks, lower=True, check_finite=False)  # v = L^-1 k*
    var = sf2 - np.einsum("ij,ij->j", v, v)  # Eq. (GPvariance): k** - v^T v
    return Posterior(mean, np.maximum(var, 0.0))


def log_marginal_likelihood(x: np.ndarray, y: np.ndarray, hyper: Hyper, grad: bool = True):
    """log p(y | X, theta) and its gradient w.r.t. (log l, log sigma, log sigma_f).

    x (n,2) m, y (n,) centred dB. GPML Alg. 2.1 line 7 and Eq. 5.9:
    d lml / d theta_j = 1/2 tr((alpha alpha^T - K^-1) dK/d theta_j).
    Returns lml, or (lml, grad (3,)) when grad=True.
    """
    n = len(y)
    L, _ = noisy_cholesky(x, hyper)
    alpha = cho_solve((L, True), y, check_finite=False)
    lml = -0.5 * float(y @ alpha) - float(np.log(np.diag(L)).sum()) - 0.5 * n * _LOG_2PI
    if not grad:
        return lml
    d2 = sq_dists(x, x)
    kf = hyper.sigma_f**2 * np.exp(-d2 / hyper.lengthscale_m**2)
    W = np.outer(alpha, alpha) - cho_solve((L, True), np.eye(n), check_finite=False)
    g_l = 0.5 * np.sum(W * (kf * (2.0 * d2 / hyper.lengthscale_m**2)))  # dK/dlog l
    g_s = 0.5 * np.trace(W) * 2.0 * hyper.sigma_noise**2  # dK/dlog sigma = 2 sigma^2 I
    g_f = 0.5 * np.sum(W * (2.0 * kf))  # dK/dlog sigma_f = 2 K_f
    return lml, np.array([g_l, g_s, g_f])


@dataclass(frozen=True)
class FitBounds:
    """Bounds of the ML fit, in natural units (m, dB, dB)."""

    lengthscale_m: tuple[float, float] = (5.0, 5000.0)
    sigma_noise: tuple[float, float] = (0.05, 30.0)
    sigma_f: tuple[float, float] = (0.05, 50.0)


def fit_hyperparameters(x: np.ndarray, y: np.ndarray, rng: np.random.Generator, bounds: FitBounds = FitBounds(),
                        n_starts: int = 4, start: Hyper | None = None) -> tuple[Hyper, float]:
    """Maximum-likelihood (l, sigma, sigma_f) with L-BFGS-B in log space, multi-start.

    x (n,2) m, y (n,) centred dB. Starts: `start` (if given) plus n_starts log-uniform
    draws from rng inside the bounds. Returns (best Hyper, its lml).
    """
    lo = np.log([bounds.lengthscale_m[0], max(bounds.sigma_noise[0], 1e-3 * bounds.sigma_f[0]), bounds.sigma_f[0]])
    hi = np.log([bounds.lengthscale_m[1], bounds.sigma_noise[1], bounds.sigma_f[1]])
    starts = [np.clip(start.as_log(), lo, hi)] if start is not None else []
    starts += list(rng.uniform(lo, hi, size=(n_starts, 3)))

    def neg(theta):
        lml, g = log_marginal_likelihood(x, y, Hyper.from_log(theta))
        return -lml, -g

    best_theta, best_val = None, np.inf
    for th0 in starts:
        res = minimize(neg, th0, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi)))
        if np.isfinite(res.fun) and res.fun < best_val:
            best_theta, best_val = res.x, float(res.fun)
    return Hyper.from_log(best_theta), -best_val


# ---------------------------------------------------------------- thin state


class GaussianProcess:
    """Incremental GP over one device's measurements.

    add() appends one (position, rssi) pair in O(n^2): a row of the Cholesky factor L
    of K + sigma^2 I and the matching row of L^-1 (kept so that the variance at m
    candidates is one BLAS triangular product, O(n^2 m), and alpha two mat-vecs).
    posterior(points) gives the predictive distribution at points (m,2) in dBm.
    Buffers double when full; nothing is re-factorised unless set_hyper() is called.
    """

    def __init__(self, hyper: Hyper, prior_mean_dbm: float | None = None, capacity: int = 64):
        self.hyper = hyper
        self.prior_mean_dbm = prior_mean_dbm
        self.jitter_events = 0
        self._cap = capacity
        self._x = np.empty((capacity, 2))
        self._y = np.empty(capacity)
        self._L = np.empty((capacity, capacity))
        self._Li = np.empty((capacity, capacity))  # L^-1, lower, grown row by row with L
        self._n = 0
        self._alpha = None  # cache, invalidated by add()
        self._Li_f = None  # Fortran copy of L^-1 for BLAS, invalidated by add()

    # --- data
    @property
    def n(self) -> int:
        return self._n

    @property
    def x(self) -> np.ndarray:
        """(n,2) positions, m."""
        return self._x[: self._n]

    @property
    def y(self) -> np.ndarray:
        """(n,) raw RSSI, dBm."""
        return self._y[: self._n]

    @property
    def L(self) -> np.ndarray:
        return self._L[: self._n, : self._n]

    @property
    def centre_dbm(self) -> float:
        """c, the level subtracted before fitting (see module docstring)."""
        if self.prior_mean_dbm is not None:
            return float(self.prior_mean_dbm)
        return float(self.y.mean()) if self._n else 0.0

    def _grow(self):
        cap, n = 2 * self._cap, self._n
        x, y, L, Li = np.empty((cap, 2)), np.empty(cap), np.empty((cap, cap)), np.empty((cap, cap))
        x[:n], y[:n], L[:n, :n], Li[:n, :n] = self.x, self.y, self.L, self._Li[:n, :n]
        self._x, self._y, self._L, self._Li, self._cap = x, y, L, Li, cap

    def add(self, xy, rssi_dbm: float) -> None:
        """Append one measurement: xy (2,) east, north m; rssi_dbm finite. O(n^2)."""
        if self._n == self._cap:
            self._grow()
        n, h = self._n, self.hyper
        p = np.asarray(xy, float).reshape(1, 2)
        jitter = JITTER_REL * h.sigma_f**2
        k_new = se_kernel(self.x, p, h.lengthscale_m, h.sigma_f)[:, 0]
        Li = self._Li[:n, :n]  # strided view: numpy hands it to BLAS without a copy
        l12 = Li @ k_new  # = L^-1 k, O(n^2)
        piv = h.sigma_f**2 + h.sigma_noise**2 + jitter - float(l12 @ l12)
        if piv < jitter:
            self.jitter_events += 1
            piv = jitter
        l22 = np.sqrt(piv)
        self._L[n, :n] = l12
        self._L[:n, n] = 0.0
        self._L[n, n] = l22
        # Row n of L^-1 from [L 0; l12 l22]^-1 = [L^-1 0; -l12 L^-1 / l22, 1/l22]: O(n^2).
        self._Li[n, :n] = (l12 @ Li) * (-1.0 / l22)
        self._Li[:n, n] = 0.0
        self._Li[n, n] = 1.0 / l22
        self._x[n] = p[0]
        self._y[n] = rssi_dbm
        self._n = n + 1
        self._alpha = None
        self._Li_f = None

    def add_batch(self, x: np.ndarray, rssi_dbm: np.ndarray) -> None:
        """Append many: x (k,2) m, rssi_dbm (k,)."""
        for p, r in zip(np.asarray(x, float), np.asarray(rssi_dbm, float)):
            self.add(p, r)

    def set_hyper(self, hyper: Hyper) -> None:
        """New hyper-parameters: re-factorise in O(n^3) (used after an ML re-fit)."""
        self.hyper = hyper
        n = self._n
        if n:
            L, _ = noisy_cholesky(self.x, hyper)
            self._L[:n, :n] = L
            self._Li[:n, :n] = solve_triangular(L, np.eye(n), lower=True, check_finite=False)
        self._alpha = None
        self._Li_f = None

    def set_positions(self, x: np.ndarray) -> None:
        """Re-place all n measurements at x (n,2) m (e.g. RTS-smoothed) and re-factorise, O(n^3)."""
        x = np.asarray(x, float).reshape(-1, 2)
        if len(x) != self._n:
            raise ValueError(f"set_positions needs {self._n} positions, got {len(x)}")
        self._x[: self._n] = x
        self.set_hyper(self.hyper)

    # --- prediction
    def _alpha_vec(self) -> np.ndarray:
        if self._alpha is None:  # alpha = (K + s^2 I)^-1 (y - c) = L^-T L^-1 (y - c), O(n^2)
            Li = self._Li[: self._n, : self._n]
            self._alpha = Li.T @ (Li @ (self.y - self.centre_dbm))
        return self._alpha

    def posterior(self, points: np.ndarray, observation_noise: bool = False) -> Posterior:
        """Predictive distribution at points (m,2) m: mean (m,) dBm, var (m,) dB^2.

        Variance of f (Eq. GPvariance) by default; of y (adds sigma^2) if observation_noise.
        """
        pts = np.asarray(points, float).reshape(-1, 2)
        h, sf2 = self.hyper, self.hyper.sigma_f**2
        if self._n == 0:
            mean, var = np.zeros(len(pts)), np.full(len(pts), sf2)
        else:
            # Same maths as predict(), with the maintained L^-1: v = L^-1 k* is a triangular
            # matrix product (BLAS trmm, ~2.5x faster than the triangular solve here).
            ks_t = se_kernel(pts, self.x, h.lengthscale_m, h.sigma_f)  # (m,n) C-order = k* (n,m) Fortran
            mean = ks_t @ self._alpha_vec()  # Eq. (GPmean)
            if self._Li_f is None:
                self._Li_f = np.asfortranarray(self._Li[: self._n, : self._n])
            v = blas.dtrmm(1.0, self._Li_f, ks_t.T, lower=1, overwrite_b=1)  # (n,m)
            var = np.maximum(sf2 - np.einsum("ij,ij->j", v, v), 0.0)  # Eq. (GPvariance)
        if observation_noise:
            var = var + h.sigma_noise**2
        return Posterior(mean + self.centre_dbm, var)

    def mean_at_data(self) -> np.ndarray:
        """Posterior mean (n,) dBm at the observed positions, in O(n):
        K alpha = (K + s^2 I) alpha - s^2 alpha = (y - c) - s^2 alpha."""
        if self._n == 0:
            return np.empty(0)
        a = self._alpha_vec()
        diag_add = self.hyper.sigma_noise**2 + JITTER_REL * self.hyper.sigma_f**2
        return self.y - diag_add * a

    def log_marginal_likelihood(self) -> float:
        """log p(y - c | X, theta) of the current data."""
        if self._n == 0:
            return 0.0
        a = self._alpha_vec()
        yc = self.y - self.centre_dbm
        return -0.5 * float(yc @ a) - float(np.log(np.diag(self.L)).sum()) - 0.5 * self._n * _LOG_2PI
