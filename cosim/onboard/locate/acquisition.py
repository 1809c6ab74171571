"""Expected improvement and the candidate points it is evaluated at.

Paper, Eq. (EI_gauss): with mu+ the greatest posterior mean over the observed
locations,

    EI(x*) = (mu - mu+) Phi(u) + sigma phi(u),   u = (mu - mu+) / sigma,
    EI(x*) = 0 where sigma = 0,

which is E[max(0, f - mu+)] for f ~ N(mu, sigma^2) (the paper writes the
expectation loosely as max{0, mu - mu+}; the closed form is the one above).
An acquisition function only sees the surrogate's `posterior(points)`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from scipy.special import ndtr

_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)


class Surrogate(Protocol):
    """What the planner and EI need of a model (BoTorch-like)."""

    def posterior(self, points: np.ndarray):  # -> (mean (m,), var (m,))
        ...


def expected_improvement(mean: np.ndarray, std: np.ndarray, best: float, xi: float = 0.0) -> np.ndarray:
    """Closed-form EI, Eq. (EI_gauss). mean (m,), std (m,) >= 0, best = mu+ -> (m,) >= 0.

    xi >= 0 (same units as mean): the exploration margin of Brochu et al. (2010),
    the paper's BO reference, Eq. 4: improvement counted over mu+ + xi. xi = 0 is the paper.
    """
    mean = np.asarray(mean, float)
    std = np.asarray(std, float)
    diff = mean - best - xi
    pos = std > 0.0
    safe = np.where(pos, std, 1.0)
    u = diff / safe
    ei = diff * ndtr(u) + safe * _INV_SQRT_2PI * np.exp(-0.5 * u * u)
    # sigma = 0: the paper sets EI = 0 (Practical note under Eq. EI_gauss).
    return np.where(pos, np.maximum(ei, 0.0), 0.0)


def uniform_candidates(rng: np.random.Generator, width_m: float, height_m: float, n: int) -> np.ndarray:
    """n points uniform in [0,w] x [0,h] -> (n,2) east, north m. The paper's n* = 350."""
    return rng.uniform((0.0, 0.0), (width_m, height_m), size=(n, 2))


def grid_candidates(width_m: float, height_m: float, spacing_m: float) -> np.ndarray:
    """Regular grid with cell centres `spacing_m` apart covering the area -> (m,2)."""
    ne = max(1, int(np.ceil(width_m / spacing_m)))
    nn = max(1, int(np.ceil(height_m / spacing_m)))
    e = (np.arange(ne) + 0.5) * (width_m / ne)
    n = (np.arange(nn) + 0.5) * (height_m / nn)
    ee, nn_ = np.meshgrid(e, n)
    return np.column_stack([ee.ravel(), nn_.ravel()])


def local_candidates(rng: np.random.Generator, center_en, radius_m: float, n: int,
                     width_m: float, height_m: float) -> np.ndarray:
    """n points uniform in the disc of radius_m around center_en (2,), clipped to the area -> (n,2)."""
    r = radius_m * np.sqrt(rng.uniform(size=n))  # sqrt: uniform over the disc's area
    a = rng.uniform(0.0, 2.0 * np.pi, size=n)
    pts = np.asarray(center_en, float)[None, :] + np.column_stack([r * np.cos(a), r * np.sin(a)])
    return np.clip(pts, (0.0, 0.0), (width_m, height_m))


def ei_at(model: Surrogate, points: np.ndarray, best: float) -> np.ndarray:
    """EI of a surrogate at points (m,2) -> (m,)."""
    mean, var = model.posterior(points)
    return expected_improvement(mean, np.sqrt(np.maximum(var, 0.0)), best)


def aggregate_max(means: list[np.ndarray], stds: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The appendix's max-aggregation over devices in F: mu~ = max_j mu_j, sigma~ = max_j sigma_j.

    means, stds: lists of (m,) arrays (one per device, same candidates) -> (mu~ (m,), sigma~ (m,)).
    """
    return np.max(np.stack(means), axis=0), np.max(np.stack(stds), axis=0)
