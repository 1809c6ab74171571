"""What a loiter would teach: the expected information gain about a phone's position.

A loiter of centre c and radius R is represented by `POINTS` places on its
circle, each hearing the scans the phone sends while the drone flies that
eighth of the circle. Under a hypothesis x_i (a particle of the posterior,
with its own fitted path loss beta_i) the outcome at place p is the scans'
mean power mu_ip = P0_i - n_i 10 log10 d(x_i, p) when heard, or silence when
it is below the sniffer's threshold. Silence is one outcome whatever the
depth, so the power is soft-clipped at the detection threshold,
mu~ = c + s softplus((mu - c) / s). Two hypotheses are then told apart at p
by the Bhattacharyya distance of equal-variance normals,
(mu~_i - mu~_j)^2 / (8 sigma_p^2), with sigma_p^2 the shadowing still unknown
at p (its kriging variance given the frames heard: ground already flown with
frames teaches little new) plus the fading averaged over the scans expected
there; places are summed as independent.

The mutual information between the position and the loiter's outcome is
estimated with the pairwise-distance lower bound of Kolchinsky & Tracey,
"Estimating Mixture Entropy with Pairwise Distances" (Entropy 19(7), 2017):

    I >= - sum_i w_i log sum_j w_j exp(-D_B(i, j))

which is 0 when no hypothesis can be told from another and log(1/w) when
all can. Pure numerics: the planner supplies particles, candidates and the
kriging variance; the cost in seconds is the planner's.
"""

from __future__ import annotations

import numpy as np
from cosim.onboard.locate.radio_model import RadioModel

POINTS = 8


def circle_points(centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(C, POINTS, 2) places on each candidate's circle."""
    a = 2.0 * np.pi * (np.arange(POINTS) + 0.5) / POINTS
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)  # (P, 2)
    return centres[:, None, :] + radii[:, None, None] * ring[None]


def pairwise_distances(particles: np.ndarray, beta: np.ndarray, model: RadioModel, places: np.ndarray,
                       up_m: float, scans_per_place: np.ndarray, new_shadow_frac: np.ndarray) -> np.ndarray:
    """Bhattacharyya distances (C, M, M) between the particles' predicted outcomes of each loiter.

    particles (M, 2), beta (2, M) the path loss fitted at each particle; places (C, P, 2);
    scans_per_place (C,) expected scans heard per place; new_shadow_frac (C, P) in [0, 1], the
    share of the shadowing variance still unknown at each place."""
    dx = places[None, :, :, 0] - particles[:, None, None, 0]  # (M, C, P)
    dy = places[None, :, :, 1] - particles[:, None, None, 1]
    g = model.log_distance(dx, dy, up_m - model.phone_height_m)
    mu = beta[0][:, None, None] - beta[1][:, None, None] * g
    c, s = model.detect_centre_dbm, model.miss_sd_db
    mu_t = c + s * np.logaddexp(0.0, (mu - c) / s)
    m = np.asarray(scans_per_place, float)[:, None]  # (C, 1)
    var = model.shadowing_sigma_db**2 * new_shadow_frac + model.nugget_var / np.maximum(m, 1.0)
    # Fewer than one scan expected at a place: it is heard from only that often.
    scale = np.sqrt(np.minimum(m, 1.0) / (8.0 * var))  # (C, P)
    a = np.transpose(mu_t * scale[None], (1, 0, 2))  # (C, M, P)
    sq = np.einsum("cmp,cmp->cm", a, a)
    return np.maximum(sq[:, :, None] + sq[:, None, :] - 2.0 * np.einsum("cip,cjp->cij", a, a), 0.0)


def expected_information(d: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Expected information gain (nats) per candidate from its pairwise distances d (C, M, M)
    and the particles' weights (M,) summing to 1 -> (C,)."""
    # log sum_j w_j exp(-D_ij); D_ii = 0 bounds it below by log w_i, so no underflow
    inner = np.log(np.exp(-d) @ weights)  # (C, M)
    return np.maximum(-(inner @ weights), 0.0)


def expected_variance_reduction(d: np.ndarray, weights: np.ndarray, particles: np.ndarray) -> np.ndarray:
    """Expected reduction (m^2) of the position posterior's variance (trace) per candidate.

    After the outcome particle i would produce, particle j keeps weight w_j exp(-D_ij) (the same
    pairwise reading of the posterior as the bound above); the expected posterior variance is
    that reweighted spread, averaged over i."""
    k = np.exp(-d) * weights[None, None, :]  # (C, M, M)
    k /= k.sum(axis=2, keepdims=True)
    sq = (particles**2).sum(axis=1)
    mean = k @ particles  # (C, M, 2)
    var_after = k @ sq - (mean**2).sum(axis=2)  # (C, M)
    m0 = weights @ particles
    var_now = weights @ sq - m0 @ m0
    return np.maximum(var_now - var_after @ weights, 0.0)
