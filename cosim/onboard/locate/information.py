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
all can.

The same predicted powers tell how long a loiter would hold the drone:
heard_fraction is the share of scans heard on the circle under each
particle, expected_wait the expected time to the first frame (a Poisson
stream per device), capped at the planner's wait timeout. Pure numerics:
the planner supplies particles, candidates and the kriging variance; the
cost in seconds is the planner's.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from cosim.onboard.locate.radio_model import RadioModel

POINTS = 8


def circle_points(centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(C, POINTS, 2) places on each candidate's circle."""
    a = 2.0 * np.pi * (np.arange(POINTS) + 0.5) / POINTS
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)  # (P, 2)
    return centres[:, None, :] + radii[:, None, None] * ring[None]


def predicted_power(particles: np.ndarray, beta: np.ndarray, model: RadioModel, places: np.ndarray,
                    up_m: float) -> np.ndarray:
    """Mean received power (dBm, (M, C, P)) at each place under each particle (M, 2) with its
    fitted path loss beta (2, M); places (C, P, 2)."""
    dx = places[None, :, :, 0] - particles[:, None, None, 0]  # (M, C, P)
    dy = places[None, :, :, 1] - particles[:, None, None, 1]
    g = model.log_distance(dx, dy, up_m - model.phone_height_m)
    return beta[0][:, None, None] - beta[1][:, None, None] * g


def heard_fraction(mu: np.ndarray, model: RadioModel, new_shadow_frac: np.ndarray) -> np.ndarray:
    """Share of the scans sent while the drone flies each candidate's circle that would be heard,
    (C, M), from the predicted power mu (M, C, P): the detection curve widened by the fading and by
    the shadowing still unknown at each place (C, P)."""
    sd = np.sqrt(model.miss_sd_db**2 + model.shadowing_sigma_db**2 * new_shadow_frac)  # (C, P)
    return ndtr((mu - model.detect_centre_dbm) / sd[None]).mean(axis=2).T


def expected_wait(rates: list[np.ndarray], weights: list[np.ndarray], timeout_s: float, steps: int = 16) -> np.ndarray:
    """Expected time (s, (C,)) until the first frame of any device, at most timeout_s.

    rates[k] (C, M_k): frames per second from device k under each of its particles, weights[k]
    (M_k,); the devices independent, each a Poisson stream given its position, so the chance that
    nothing is heard for t is the product over devices of sum_i w_i exp(-rate_i t), integrated over
    [0, timeout_s] (midpoint rule)."""
    t = (np.arange(steps) + 0.5) * (timeout_s / steps)
    survive = np.ones((rates[0].shape[0], steps))
    for r, w in zip(rates, weights):
        survive *= np.einsum("cm,cmt->ct", np.broadcast_to(w, r.shape), np.exp(-r[:, :, None] * t))
    return survive.sum(axis=1) * (timeout_s / steps)


def pairwise_distances(mu: np.ndarray, model: RadioModel, scans_per_place: np.ndarray,
                       new_shadow_frac: np.ndarray) -> np.ndarray:
    """Bhattacharyya distances (C, M, M) between the particles' predicted outcomes of each loiter.

    mu (M, C, P) the particles' predicted power at each place (predicted_power); scans_per_place
    (C,) expected scans heard per place; new_shadow_frac (C, P) in [0, 1], the share of the
    shadowing variance still unknown at each place."""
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
    k = _reweighted(d, weights)
    sq = (particles**2).sum(axis=1)
    mean = k @ particles  # (C, M, 2)
    var_after = k @ sq - (mean**2).sum(axis=2)  # (C, M)
    m0 = weights @ particles
    var_now = weights @ sq - m0 @ m0
    return np.maximum(var_now - var_after @ weights, 0.0)


def expected_distance_reduction(d: np.ndarray, weights: np.ndarray, particles: np.ndarray) -> np.ndarray:
    """Expected reduction (m) of the posterior's mean distance to its centre per candidate.

    The same reweighting as expected_variance_reduction, scored on the first moment: the distance
    a ground team walks from the estimate. The variance squares far places of little weight and
    chases them; the information is blind to the size of a single blob; the mean distance is
    neither."""
    k = _reweighted(d, weights)
    mean = k @ particles  # (C, M, 2)
    dist = np.hypot(particles[None, None, :, 0] - mean[:, :, None, 0],
                    particles[None, None, :, 1] - mean[:, :, None, 1])  # (C, M, M)
    after = np.einsum("cij,cij->ci", k, dist) @ weights
    return np.maximum(mean_distance(weights, particles) - after, 0.0)


def mean_distance(weights: np.ndarray, particles: np.ndarray) -> float:
    """The posterior's mean distance (m) to its weighted mean."""
    m0 = weights @ particles
    return float(weights @ np.hypot(particles[:, 0] - m0[0], particles[:, 1] - m0[1]))


def _reweighted(d: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(C, M, M): the weights particle j keeps after the outcome particle i would produce,
    w_j exp(-D_ij) normalised over j (the pairwise reading of the posterior of the bound above)."""
    k = np.exp(-d) * weights[None, None, :]
    return k / k.sum(axis=2, keepdims=True)
