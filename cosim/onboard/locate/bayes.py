"""The Bayesian locator: the posterior over a phone's ground position from radio physics and silence.

For each position x on a grid over the area (plus a margin), the frames heard,
y (dBm) at drone positions r_i, are Gaussian given x (radio_model.py):

    y = A(x) beta + S + F,   A(x) = [1, -10 log10 d_i(x)],   beta = (P0, n) ~ N(b0, B0),
    cov(S + F) = C = shadowing_sigma^2 exp(-|r_i - r_j| / d_c) + white,

so P0 and n are marginalised in closed form (Bayesian linear regression, e.g.
Rasmussen & Williams 2006, section 2.7): with Lambda = A' C^-1 A + B0^-1 and
h = A' C^-1 y + B0^-1 b0,

    log p(y | x) = 1/2 h' Lambda^-1 h - 1/2 log |Lambda| + const,

and beta | x, y ~ N(Lambda^-1 h, Lambda^-1). C does not depend on x: its
Cholesky factor grows by one row per frame, and the whitened columns
L^-1 A(x) for every cell grow by one row too (forward substitution, O(n G)
per frame), so the five sums the formula needs are running sums.

Silence (silence.py) multiplies in the probability that every scan the phone
should have sent while the drone flew a silent block was missed. The power
at a block is kriged from the frames heard near it (universal kriging: the
conditional shadowing mean and variance given those frames, and the
uncertainty of beta given x), so silence next to frames heard strong is
weighed against them, not as if the shadowing there were unknown. Blocks are
taken as independent of each other given the frames heard (they are a
decorrelation distance apart).

The posterior is evaluated on the coarse grid, then on a grid four times finer
over the cells that carry its mass, by cubic interpolation of the log
posterior (smooth at the cell scale: the drone flies 80 m up). From the fine
grid come the estimate, the 90 % credible region and the particles the
planner reasons with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.linalg import solve_triangular
from scipy.special import log_ndtr, logsumexp
from scipy.spatial import ConvexHull, QhullError, cKDTree

from cosim.onboard.locate.area import Area
from cosim.onboard.locate.radio_model import RadioModel
from cosim.onboard.locate.silence import thinning_fit

SUPPORT_NATS = 14.0  # cells this far below the peak carry < 1e-6 of its density
FINE = 4  # fine cells per coarse cell side
BETA_NODES = 3  # Gauss-Hermite nodes per axis of the path-loss parameters (P0, n)
_XI, _WI = np.polynomial.hermite_e.hermegauss(BETA_NODES)
_NODES = [(x1, x2) for x1 in _XI for x2 in _XI]
_LOG_W = [math.log(w1 * w2 / (2.0 * math.pi)) for w1 in _WI for w2 in _WI]


@dataclass(frozen=True)
class Grid:
    """Cell centres x0 + (i + 1/2) cell_m east, y0 + (j + 1/2) cell_m north; row j, column i."""

    x0: float
    y0: float
    cell_m: float
    nx: int
    ny: int

    @classmethod
    def covering(cls, area: Area, margin_m: float, max_cells: int = 4096, min_cell_m: float = 15.0) -> "Grid":
        w, h = area.width_m + 2 * margin_m, area.height_m + 2 * margin_m
        cell = max(min_cell_m, math.sqrt(w * h / max_cells))
        return cls(-margin_m, -margin_m, cell, int(math.ceil(w / cell)), int(math.ceil(h / cell)))

    @property
    def centres(self) -> np.ndarray:
        xs = self.x0 + (np.arange(self.nx) + 0.5) * self.cell_m
        ys = self.y0 + (np.arange(self.ny) + 0.5) * self.cell_m
        return np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)

    def index_coords(self, xy: np.ndarray) -> np.ndarray:
        """(2, N) fractional (row, column) of points, for ndimage.map_coordinates."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.stack([(xy[:, 1] - self.y0) / self.cell_m - 0.5, (xy[:, 0] - self.x0) / self.cell_m - 0.5])


@dataclass(frozen=True)
class Region:
    """A credible region: its area (m^2, of the fine cells in it), the convex polygon around it
    (ENU m, counter-clockwise) and the density cutoff that defines it (fine-cell weight)."""

    level: float
    area_m2: float
    polygon_en: tuple[tuple[float, float], ...]
    cutoff: float


@dataclass
class PosteriorView:
    """The posterior at one moment: fine-grid points and weights (sum 1), the estimate, the region."""

    points: np.ndarray  # (P, 2) ENU m
    weights: np.ndarray  # (P,)
    fine_cell_m: float
    estimate_en: tuple[float, float]
    region90: Region
    log_post: np.ndarray  # (ny, nx) coarse log posterior (unnormalised)
    grid: Grid
    log_norm: float  # log of the fine weights' sum before normalising

    def region(self, level: float) -> Region:
        return highest_density_region(self.points, self.weights, self.fine_cell_m, level)

    def contains(self, xy, region: Region | None = None) -> bool:
        """Is the point inside the region (default: the 90 % one)?"""
        region = region or self.region90
        lp = ndimage.map_coordinates(self.log_post, self.grid.index_coords(xy), order=3, mode="nearest")[0]
        inside = (self.grid.x0 <= xy[0] <= self.grid.x0 + self.grid.nx * self.grid.cell_m
                  and self.grid.y0 <= xy[1] <= self.grid.y0 + self.grid.ny * self.grid.cell_m)
        return bool(inside and math.exp(lp - self.log_norm) >= region.cutoff)

    def mean_cov(self) -> tuple[np.ndarray, np.ndarray]:
        m = self.weights @ self.points
        d = self.points - m
        return m, (self.weights[:, None] * d).T @ d

    def particles(self, rng: np.random.Generator, m: int) -> tuple[np.ndarray, np.ndarray]:
        """m points by systematic resampling, merged: (points (k, 2), weights (k,) summing to 1)."""
        c = np.cumsum(self.weights)
        idx = np.searchsorted(c, (rng.random() + np.arange(m)) / m * c[-1])
        idx = np.minimum(idx, len(self.weights) - 1)
        uniq, counts = np.unique(idx, return_counts=True)
        return self.points[uniq], counts / counts.sum()


def geometric_median(points: np.ndarray, weights: np.ndarray, iters: int = 30) -> np.ndarray:
    """Weiszfeld's iteration from the mean: the point minimising the expected distance."""
    x = weights @ points
    for _ in range(iters):
        d = np.maximum(np.hypot(*(points - x).T), 1e-6)
        w = weights / d
        x_new = w @ points / w.sum()
        if np.hypot(*(x_new - x)) < 1e-3:
            return x_new
        x = x_new
    return x


def highest_density_region(points: np.ndarray, weights: np.ndarray, cell_m: float, level: float) -> Region:
    order = np.argsort(weights)[::-1]
    k = int(np.searchsorted(np.cumsum(weights[order]), level)) + 1
    inside = order[:k]
    h = 0.5 * cell_m
    corners = (points[inside][:, None, :] + np.array([[-h, -h], [h, -h], [h, h], [-h, h]])[None]).reshape(-1, 2)
    try:
        hull = ConvexHull(corners)
        poly = tuple((float(corners[v, 0]), float(corners[v, 1])) for v in hull.vertices)
    except QhullError:
        poly = tuple(map(tuple, corners[:4].tolist()))
    return Region(level, float(k * cell_m**2), poly, float(weights[order[k - 1]]))


class DevicePosterior:
    """One device's posterior. `add(rssi, e, n, up)` per frame heard; `evaluate(blocks)` -> PosteriorView.

    blocks: the device's silent blocks (centres (K, 2), up (K,), expected missed scans (K,)).
    """

    def __init__(self, area: Area, model: RadioModel, grid: Grid, margin_prior: float = 0.25):
        self.area = area
        self.model = model
        self.grid = grid
        self.xy = grid.centres
        inside = ((self.xy[:, 0] >= 0) & (self.xy[:, 0] <= area.width_m)
                  & (self.xy[:, 1] >= 0) & (self.xy[:, 1] <= area.height_m))
        self.log_prior = np.where(inside, 0.0, math.log(margin_prior))
        self.n = 0
        cap, G = 64, len(self.xy)
        self._r = np.empty((cap, 2))
        self._up = np.empty(cap)
        self._y = np.empty(cap)
        self._L = np.zeros((cap, cap))
        self._u = np.empty(cap)
        self._z = np.empty(cap)
        self._w = np.empty((cap, G))  # whitened -10 log10 d columns
        self._g = np.empty((cap, G))  # 10 log10 d of each frame to every cell
        self._sgg = np.zeros(G)
        self._sg1 = np.zeros(G)
        self._sgy = np.zeros(G)
        self._s11 = self._s1y = 0.0
        self._tree: cKDTree | None = None
        self._tree_n = 0

    # ---------------------------------------------------------------- frames
    def _grow(self) -> None:
        cap = 2 * self._r.shape[0]
        for name in ("_r", "_up", "_y", "_u", "_z", "_w", "_g"):
            old = getattr(self, name)
            new = np.empty((cap,) + old.shape[1:])
            new[: self.n] = old[: self.n]
            setattr(self, name, new)
        L = np.zeros((cap, cap))
        L[: self.n, : self.n] = self._L[: self.n, : self.n]
        self._L = L

    def add(self, rssi_dbm: float, east_m: float, north_m: float, up_m: float) -> None:
        if self.n == self._r.shape[0]:
            self._grow()
        i, m = self.n, self.model
        g = m.log_distance(self.xy[:, 0] - east_m, self.xy[:, 1] - north_m, up_m - m.phone_height_m)
        k = m.shadow_cov(np.hypot(self._r[:i, 0] - east_m, self._r[:i, 1] - north_m))
        l = solve_triangular(self._L[:i, :i], k, lower=True, check_finite=False) if i else np.empty(0)
        lii = math.sqrt(max(m.shadowing_sigma_db**2 + m.nugget_var - float(l @ l), 1e-9))
        self._L[i, :i], self._L[i, i] = l, lii
        u = (1.0 - float(l @ self._u[:i])) / lii
        z = (float(rssi_dbm) - float(l @ self._z[:i])) / lii
        w = (g - l @ self._w[:i]) / lii
        self._r[i] = (east_m, north_m)
        self._up[i], self._y[i], self._u[i], self._z[i], self._w[i], self._g[i] = up_m, rssi_dbm, u, z, w, g
        self._sgg += w * w
        self._sg1 += w * u
        self._sgy += w * z
        self._s11 += u * u
        self._s1y += u * z
        self.n += 1

    @property
    def positions_en(self) -> np.ndarray:
        return self._r[: self.n]

    @property
    def rssi_dbm(self) -> np.ndarray:
        return self._y[: self.n]

    # ------------------------------------------------------------- posterior
    def path_loss_fit(self, cells=slice(None)):
        """Per cell: (log p(y | x) up to a constant, beta mean (2, N), beta covariance (3, N): s00, s01, s11)."""
        m = self.model
        l00 = self._s11 + 1.0 / m.p0_sd_db**2
        l01 = -self._sg1[cells]
        l11 = self._sgg[cells] + 1.0 / m.exponent_sd**2
        h0 = self._s1y + m.p0_mean_db / m.p0_sd_db**2
        h1 = -self._sgy[cells] + m.exponent_mean / m.exponent_sd**2
        det = l00 * l11 - l01 * l01
        s00, s01, s11 = l11 / det, -l01 / det, l00 / det
        b0, b1 = s00 * h0 + s01 * h1, s01 * h0 + s11 * h1
        ll = 0.5 * (h0 * b0 + h1 * b1) - 0.5 * np.log(det)
        return ll, np.stack([b0, b1]), np.stack([s00, s01, s11])

    def _kriging(self, centres: np.ndarray):
        """Per block: neighbour frames and the weights that krige the shadowing from them."""
        m = self.model
        if self._tree is None or self._tree_n != self.n:
            self._tree = cKDTree(self._r[: self.n]) if self.n else None
            self._tree_n = self.n
        out = []
        radius = 3.0 * m.decorrelation_m
        near = self._tree.query_ball_point(centres, radius) if self._tree is not None else [[] for _ in centres]
        for c, nb in zip(centres, near):
            if not nb:
                out.append(None)
                continue
            nb = np.asarray(nb)
            r = self._r[nb]
            cnn = m.shadow_cov(np.hypot(r[:, None, 0] - r[None, :, 0], r[:, None, 1] - r[None, :, 1]))
            cnn[np.diag_indices_from(cnn)] += m.nugget_var
            k = m.shadow_cov(np.hypot(r[:, 0] - c[0], r[:, 1] - c[1]))
            w = np.linalg.solve(cnn, k)
            out.append((nb, w, m.shadowing_sigma_db**2 - float(w @ k), float(w.sum()), float(w @ self._y[nb])))
        return out

    def log_silence(self, blocks, cells: np.ndarray, beta: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """log P(every silent block's scans all missed | x) at `cells`.

        beta = (P0, n) is common to all blocks: a weak phone explains every silence at once.
        So it is integrated jointly, over Gauss-Hermite nodes of its posterior given x
        (BETA_NODES per axis), not block by block (which would multiply the blocks'
        marginal miss probabilities and overstate the silence)."""
        centres, up, m_scans = blocks
        model = self.model
        if len(centres) == 0:
            return np.zeros(len(cells))
        xy = self.xy[cells]
        g = model.log_distance(xy[None, :, 0] - centres[:, None, 0], xy[None, :, 1] - centres[:, None, 1],
                               (up - model.phone_height_m)[:, None])  # (K, N)
        K = len(centres)
        f0, cy, v0 = np.ones(K), np.zeros(K), np.full(K, model.shadowing_sigma_db**2)
        for k, kr in enumerate(self._kriging(centres)):
            if kr is not None:
                nb, w, v0[k], sw, cy[k] = kr
                f0[k] = 1.0 - sw
                g[k] -= w @ self._g[nb][:, cells]
        z, s = thinning_fit(m_scans)
        sd1 = model.miss_sd_db
        thresh = (model.detect_centre_dbm - cy + z * sd1)[:, None]  # (K, 1)
        scale = np.sqrt((s * sd1) ** 2 + v0)[:, None]
        floor = -np.asarray(m_scans, float)[:, None]
        rest = np.log1p(-np.exp(floor))
        # beta | x ~ N(beta, Sigma): nodes beta + chol(Sigma) xi
        a = np.sqrt(sigma[0])
        b = sigma[1] / a
        c = np.sqrt(np.maximum(sigma[2] - b * b, 0.0))
        out = []
        for (x1, x2), lw in zip(_NODES, _LOG_W):
            b0 = beta[0] + a * x1
            b1 = beta[1] + b * x1 + c * x2
            mean = f0[:, None] * b0[None, :] - g * b1[None, :]
            out.append(lw + np.logaddexp(floor, rest + log_ndtr((thresh - mean) / scale)).sum(axis=0))
        return logsumexp(np.stack(out), axis=0)

    def evaluate(self, blocks=None) -> PosteriorView:
        ll, beta, sigma = self.path_loss_fit()
        lp = self.log_prior + ll
        if blocks is not None and len(blocks[0]):
            # Silence is evaluated where the frames heard leave mass; elsewhere it can only lower
            # what is already negligible.
            cells = np.flatnonzero(lp > lp.max() - SUPPORT_NATS - 10.0)
            lp_cells = lp[cells] + self.log_silence(blocks, cells, beta[:, cells], sigma[:, cells])
            lp = np.full_like(lp, -np.inf)
            lp[cells] = lp_cells
            lp = np.maximum(lp, lp_cells.max() - 60.0)  # a floor keeps the spline finite
        return self._view(lp.reshape(self.grid.ny, self.grid.nx))

    def _view(self, lp: np.ndarray) -> PosteriorView:
        g = self.grid
        rows, cols = np.nonzero(lp > lp.max() - SUPPORT_NATS)
        r0, r1 = max(rows.min() - 1, 0), min(rows.max() + 1, g.ny - 1)
        c0, c1 = max(cols.min() - 1, 0), min(cols.max() + 1, g.nx - 1)
        fine = FINE if (r1 - r0 + 1) * (c1 - c0 + 1) * FINE**2 <= 40000 else 2
        fr = r0 - 0.5 + (np.arange((r1 - r0 + 1) * fine) + 0.5) / fine
        fc = c0 - 0.5 + (np.arange((c1 - c0 + 1) * fine) + 0.5) / fine
        RR, CC = np.meshgrid(fr, fc, indexing="ij")
        coeffs = ndimage.spline_filter(lp, order=3, mode="nearest")
        flp = ndimage.map_coordinates(coeffs, [RR.ravel(), CC.ravel()], order=3, mode="nearest", prefilter=False)
        pts = np.stack([g.x0 + (CC.ravel() + 0.5) * g.cell_m, g.y0 + (RR.ravel() + 0.5) * g.cell_m], axis=1)
        top = flp.max()
        w = np.exp(flp - top)
        s = w.sum()
        w /= s
        est = geometric_median(pts, w)
        est = self.area.clip(est)
        cell = g.cell_m / fine
        return PosteriorView(pts, w, cell, (float(est[0]), float(est[1])),
                             highest_density_region(pts, w, cell, 0.9), lp, g, float(top + math.log(s)))
