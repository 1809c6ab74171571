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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.linalg import solve_triangular
from scipy.special import ndtr
from scipy.spatial import ConvexHull, QhullError, cKDTree

from cosim.onboard.locate.area import Area
from cosim.onboard.locate.radio_model import RadioModel
from cosim.onboard.locate.silence import thinning_fit

SUPPORT_NATS = 14.0  # cells this far below the peak carry < 1e-6 of its density
FINE = 4  # fine cells per coarse cell side, at most
MAX_FINE_POINTS = 4000  # in the box of the support: the 90 % region gets a few hundred
# Nodes (standard normal, 2-D) and log weights integrating the path-loss parameters (P0, n).
_R3 = math.sqrt(3.0)
_NODES = tuple(zip(((0.0, 0.0), (_R3, 0.0), (-_R3, 0.0), (0.0, _R3), (0.0, -_R3)),
                   (math.log(1 / 3),) + (math.log(1 / 6),) * 4))
# The silence term is re-evaluated when SILENCE_EVERY_S of flight has passed or the frames
# heard grew by SILENCE_GROWTH since it was: it moves slowly, and it costs most.
SILENCE_EVERY_S = 30.0
SILENCE_GROWTH = 1.5
REFRESH_EVERY = 8  # every so many evaluations, silence is evaluated over all the frames' support
DECIMATE_ABOVE = 1600  # core boxes of more cells get the silence on every other row and column
CORE_NATS = 6.0  # cells this close to the peak are the core (a normal posterior holds 99.75 % there)
TAIL_STEP = 6
KRIGING_NEIGHBOURS = 12
NEAR_M = 300.0  # blocks farther than this from the support box are evaluated FAR_STEP_M apart
FAR_STEP_M = 100.0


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


@dataclass(frozen=True)
class _Kriged:
    """Per block: neighbour frame indices (K, k), kriging weights (K, k), conditional shadowing
    variance (K,), and the neighbours' RSSI (K, k)."""

    idx: np.ndarray
    w: np.ndarray
    v0: np.ndarray
    y: np.ndarray | None = None

    def __post_init__(self):
        if self.y is None:
            object.__setattr__(self, "y", np.zeros_like(self.w))

    def __getitem__(self, mask) -> "_Kriged":
        return _Kriged(self.idx[mask], self.w[mask], self.v0[mask], self.y[mask])


def _combine_nodes(sums: np.ndarray) -> np.ndarray:
    """log of the weighted sum over integration nodes of exp(node sums): (nodes, N) -> (N,)."""
    top = sums.max(axis=0)
    return top + np.log(np.exp(sums - top).sum(axis=0))


def geometric_median(points: np.ndarray, weights: np.ndarray, iters: int = 30, tol_m: float = 0.05) -> np.ndarray:
    """Weiszfeld's iteration from the mean: the point minimising the expected distance."""
    x = weights @ points
    for _ in range(iters):
        d = np.maximum(np.hypot(*(points - x).T), 1e-6)
        w = weights / d
        x_new = w @ points / w.sum()
        if np.hypot(*(x_new - x)) < tol_m:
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
        self._sil: np.ndarray | None = None  # the last silence term on the grid
        self._sil_t, self._sil_n = -math.inf, 0  # when, and on how many frames, it was evaluated
        self._t_first = math.inf  # when the silence term was first evaluated
        self._evals = 0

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

    def _kriging(self, centres: np.ndarray) -> "_Kriged":
        """The weights that krige the shadowing at each block from the frames heard near it.

        The KRIGING_NEIGHBOURS nearest frames within three decorrelation distances: with an
        exponential covariance the nearest screen the rest (Stein 1999, the screening effect).
        A missing neighbour gets weight 0, so all blocks solve as one stacked system."""
        m = self.model
        K = len(centres)
        if self.n == 0 or K == 0:
            return _Kriged(np.zeros((K, 1), int), np.zeros((K, 1)), np.full(K, m.shadowing_sigma_db**2))
        if self._tree is None or self._tree_n != self.n:
            self._tree = cKDTree(self._r[: self.n])
            self._tree_n = self.n
        k_nb = min(KRIGING_NEIGHBOURS, self.n)
        dist, idx = self._tree.query(centres, k=k_nb, distance_upper_bound=3.0 * m.decorrelation_m)
        dist, idx = dist.reshape(K, k_nb), idx.reshape(K, k_nb)
        ok = np.isfinite(dist)
        idx = np.where(ok, idx, 0)
        r = self._r[idx]  # (K, k, 2)
        c = m.shadow_cov(np.hypot(r[:, :, None, 0] - r[:, None, :, 0], r[:, :, None, 1] - r[:, None, :, 1]))
        both = ok[:, :, None] & ok[:, None, :]
        eye = np.eye(k_nb, dtype=bool)[None]
        c = np.where(both, c, 0.0) + np.where(eye, np.where(ok[:, :, None], m.nugget_var, 1.0), 0.0)
        kv = np.where(ok, m.shadow_cov(dist), 0.0)
        w = np.linalg.solve(c, kv[:, :, None])[:, :, 0]
        return _Kriged(idx, w, m.shadowing_sigma_db**2 - (w * kv).sum(axis=1), self._y[idx])

    def log_silence(self, blocks, cells: np.ndarray, beta: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """log P(every silent block's scans all missed | x) at `cells`.

        beta = (P0, n) is common to all blocks: a weak phone explains every silence at once.
        So it is integrated jointly, over nodes of its posterior given x, not block by block
        (which would multiply the blocks' marginal miss probabilities and overstate the
        silence)."""
        kriged = self._kriging(blocks[0])
        return _combine_nodes(self._node_sums(blocks, kriged, cells, beta[:, cells], sigma[:, cells]))

    def _node_sums(self, blocks, kriged, cells: np.ndarray, beta: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """(nodes, N): per integration node of beta, the sum over blocks of log P(missed).
        kriged: the blocks' kriging from the frames heard (`_kriging`)."""
        centres, up, m_scans = blocks
        model = self.model
        if len(centres) == 0:
            return np.zeros((len(_NODES), len(cells)))
        xy = self.xy[cells]
        g = model.log_distance(xy[None, :, 0] - centres[:, None, 0], xy[None, :, 1] - centres[:, None, 1],
                               (up - model.phone_height_m)[:, None])  # (K, N)
        f0, cy, v0 = 1.0 - kriged.w.sum(axis=1), (kriged.w * kriged.y).sum(axis=1), kriged.v0
        if self.n:
            g -= np.einsum("kj,kjn->kn", kriged.w, self._g[kriged.idx[:, :, None], cells[None, None, :]])
        z, s = thinning_fit(m_scans)
        sd1 = model.miss_sd_db
        thresh = (model.detect_centre_dbm - cy + z * sd1)[:, None]  # (K, 1)
        var0 = ((s * sd1) ** 2 + v0)[:, None]
        m = np.asarray(m_scans, float)[:, None]
        floor, reach = np.exp(-m), -np.expm1(-m)  # P = floor + reach * Phi(u)
        # beta | x ~ N(beta, Sigma): the degree-3 cubature of a 2-D normal (the unscented
        # transform with kappa = 1) in Sigma's Cholesky basis. Three nodes along its major
        # axis alone, the minor axis's variance folded into each block, lost 5 points of
        # coverage of the credible regions; nine Gauss-Hermite nodes gained none.
        a = np.sqrt(sigma[0])
        b = sigma[1] / a
        c = np.sqrt(np.maximum(sigma[2] - b * b, 0.0))
        inv_sd = 1.0 / np.sqrt(var0)
        u0 = (thresh - f0[:, None] * beta[0][None, :] + g * beta[1][None, :]) * inv_sd
        du1 = (f0[:, None] * a[None, :] - g * b[None, :]) * inv_sd  # d u / d xi1, with a minus sign
        du2 = -(g * c[None, :]) * inv_sd
        return np.stack([lw + np.log(floor + reach * ndtr(u0 - x1 * du1 - x2 * du2)).sum(axis=0)
                         for (x1, x2), lw in _NODES])

    def silence_due(self, t_s: float) -> bool:
        """Is the silence term stale: SILENCE_EVERY_S old (less early on: a quarter of the time
        since the device was first heard, at least 5 s), or the frames SILENCE_GROWTH times more?"""
        if self._sil is None:
            return True
        every = min(SILENCE_EVERY_S, max(5.0, 0.25 * (t_s - self._t_first)))
        return t_s - self._sil_t >= every or self.n >= SILENCE_GROWTH * self._sil_n

    def evaluate(self, blocks: Callable[[], tuple] | None = None, t_s: float = math.inf) -> PosteriorView:
        """The posterior now. blocks() gives the silent blocks (centres (K, 2), up (K,), expected
        missed scans (K,)); it is called only when the silence term is due (silence_due)."""
        ll, beta, sigma = self.path_loss_fit()
        lp = self.log_prior + ll
        if blocks is not None:
            if self.silence_due(t_s):
                self._silence_everywhere(blocks(), lp, beta, sigma)
                self._sil_t, self._sil_n = t_s, self.n
                self._t_first = min(self._t_first, t_s)
            if self._sil is not None:
                lp = lp + self._sil
                lp = np.maximum(lp, lp.max() - 60.0)  # a floor keeps the spline finite
        return self._view(lp.reshape(self.grid.ny, self.grid.nx))

    def _silence_everywhere(self, blocks, lp_heard: np.ndarray, beta, sigma) -> None:
        """The silence log-likelihood on the grid (self._sil), -inf where it leaves no mass.

        Evaluated where the frames heard and the last silence leave mass (silence only
        lowers a cell; every REFRESH_EVERY evaluations, wherever the frames alone leave
        mass), on every other row and column of a large support box, bilinear between
        (the silence term is smooth at the cell scale: the drone flies 80 m up). In
        between, frames update the rest of the posterior exactly."""
        g = self.grid
        if len(blocks[0]) == 0:
            self._sil = np.zeros(len(lp_heard))
            return
        if self._evals % REFRESH_EVERY == 0 or self._sil is None:
            guess = lp_heard
        else:
            guess = lp_heard + np.where(np.isfinite(self._sil), self._sil, -np.inf)
        self._evals += 1
        top = guess.max()
        keep = guess > top - SUPPORT_NATS - 6.0
        out = np.full(len(lp_heard), -np.inf)
        # The core, where the mass is, gets the silence cell by cell (every other cell in a
        # large box); the tail, which only needs to stay negligible, a lattice TAIL_STEP apart.
        # Both integrate beta jointly: folding its spread into each block in the tail made the
        # tail too unlikely, the mass crowd into the core, and the 90 % region hold the truth
        # in 80 % of closed-loop runs instead of 89 %.
        core = guess > top - CORE_NATS
        kriged = self._kriging(blocks[0])
        for cells, coarse in ((core, False), (keep & ~core, True)):
            if cells.any():
                rows, cols = np.divmod(np.flatnonzero(cells), g.nx)
                out[rows * g.nx + cols] = self._silence_at(blocks, kriged, rows, cols, coarse, beta, sigma)
        self._sil = out

    def _silence_at(self, blocks, kriged, rows, cols, coarse: bool, beta, sigma) -> np.ndarray:
        g = self.grid
        r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
        step = TAIL_STEP if coarse else 2 if (r1 - r0 + 1) * (c1 - c0 + 1) > DECIMATE_ABOVE else 1
        # Blocks far from the box vary slowly over it: a lattice FAR_STEP_M apart does for them.
        centres = blocks[0]
        bx0, bx1 = g.x0 + c0 * g.cell_m, g.x0 + (c1 + 1) * g.cell_m
        by0, by1 = g.y0 + r0 * g.cell_m, g.y0 + (r1 + 1) * g.cell_m
        d_box = np.hypot(np.maximum(0, np.maximum(bx0 - centres[:, 0], centres[:, 0] - bx1)),
                         np.maximum(0, np.maximum(by0 - centres[:, 1], centres[:, 1] - by1)))
        near = d_box <= NEAR_M
        sums = np.zeros((len(_NODES), len(rows)))
        for mask, st in ((near, step), (~near, max(step, int(round(FAR_STEP_M / g.cell_m))))):
            if mask.any():
                sub = tuple(b[mask] for b in blocks)
                sums += self._node_sums_on(sub, kriged[mask], rows, cols, (r0, r1, c0, c1), st, beta, sigma)
        return _combine_nodes(sums)

    def _node_sums_on(self, blocks, kriged, rows, cols, box, step: int, beta, sigma) -> np.ndarray:
        """Node sums at the support cells (rows, cols), from a lattice `step` cells apart, bilinear."""
        g = self.grid
        r0, r1, c0, c1 = box
        rr = np.unique(np.r_[np.arange(r0, r1 + 1, step), r1])
        cc = np.unique(np.r_[np.arange(c0, c1 + 1, step), c1])
        cells = (rr[:, None] * g.nx + cc[None, :]).ravel()
        sums = self._node_sums(blocks, kriged, cells, beta[:, cells], sigma[:, cells])
        if step == 1:
            pos = {c: i for i, c in enumerate(cells)}
            return sums[:, [pos[c] for c in rows * g.nx + cols]]
        # bilinear in index space on the (possibly uneven at its last row/column) lattice
        ir = np.clip(np.searchsorted(rr, rows, side="right") - 1, 0, max(len(rr) - 2, 0))
        ic = np.clip(np.searchsorted(cc, cols, side="right") - 1, 0, max(len(cc) - 2, 0))
        ir1, ic1 = np.minimum(ir + 1, len(rr) - 1), np.minimum(ic + 1, len(cc) - 1)
        fr = np.where(ir1 > ir, (rows - rr[ir]) / np.maximum(rr[ir1] - rr[ir], 1), 0.0)
        fc = np.where(ic1 > ic, (cols - cc[ic]) / np.maximum(cc[ic1] - cc[ic], 1), 0.0)
        s = sums.reshape(len(_NODES), len(rr), len(cc))
        return ((1 - fr) * (1 - fc) * s[:, ir, ic] + (1 - fr) * fc * s[:, ir, ic1]
                + fr * (1 - fc) * s[:, ir1, ic] + fr * fc * s[:, ir1, ic1])

    def _view(self, lp: np.ndarray) -> PosteriorView:
        g = self.grid
        rows, cols = np.nonzero(lp > lp.max() - SUPPORT_NATS)
        r0, r1 = max(rows.min() - 1, 0), min(rows.max() + 1, g.ny - 1)
        c0, c1 = max(cols.min() - 1, 0), min(cols.max() + 1, g.nx - 1)
        box = (r1 - r0 + 1) * (c1 - c0 + 1)
        fine = next((f for f in range(FINE, 1, -1) if box * f * f <= MAX_FINE_POINTS), 1)
        fr = r0 - 0.5 + (np.arange((r1 - r0 + 1) * fine) + 0.5) / fine
        fc = c0 - 0.5 + (np.arange((c1 - c0 + 1) * fine) + 0.5) / fine
        RR, CC = np.meshgrid(fr, fc, indexing="ij")
        coeffs = ndimage.spline_filter(lp, order=3, mode="nearest")
        flp = ndimage.map_coordinates(coeffs, [RR.ravel(), CC.ravel()], order=3, mode="nearest", prefilter=False)
        pts = np.stack([g.x0 + (CC.ravel() + 0.5) * g.cell_m, g.y0 + (RR.ravel() + 0.5) * g.cell_m], axis=1)
        top = flp.max()
        keep = flp > top - SUPPORT_NATS - 4.0  # the rest holds < 1e-7 of the mass
        flp, pts = flp[keep], pts[keep]
        w = np.exp(flp - top)
        s = w.sum()
        w /= s
        est = geometric_median(pts, w)
        est = self.area.clip(est)
        cell = g.cell_m / fine
        return PosteriorView(pts, w, cell, (float(est[0]), float(est[1])),
                             highest_density_region(pts, w, cell, 0.9), lp, g, float(top + math.log(s)))
