"""Silence as evidence: where the drone flew while a phone should have probed, and heard nothing.

`silence_blocks` turns the flown track into blocks of silent exposure for one
device: every track sample counts its duration, except within half a probe
interval of a scan that was heard (the scan was that probe) and the last half
interval (a frame may still be on its way). Samples are pooled on a lattice
of `block_m` squares, each block at its exposure-weighted mean position; a
block's expected number of missed scans is its exposure over the interval.
Pooling matters: the shadowing is nearly the same within a block, so ten
missed scans at one place are far weaker evidence than ten at ten places.

`log_miss_probability` is the probability that no scan from a block was
heard when m scans are expected there. The scans are taken as a Poisson
stream (the rhythm is known only on average, and a block may be flown in less
than one interval, so it holds a scan or not): given the shadowing S there,
each scan is decoded with probability p(S) = Phi((P + S + F - c) / sd_1), and

    P(none heard | S) = E[(1 - p)^N] = exp(-m p(S)),   N ~ Poisson(m),

which never falls below exp(-m): half an expected scan can never say more than
that. Written as exp(-m) + (1 - exp(-m)) h(z), h falls from 1 to 0 like a
normal tail; h is fitted by one (its quartiles, in closed form), and the
shadowing, normal given the frames heard and the path loss, then integrates
in closed form:

    P(none heard) ~= exp(-m) + (1 - exp(-m)) Phi((c + z_m sd_1 - mean) / sqrt(s_m^2 sd_1^2 + var))

For large m this is "the link is bad here": a long silence at one place says
the shadowing there is deep, not more.
"""

from __future__ import annotations

import numpy as np
from scipy.special import log_ndtr, ndtri

_Q = 0.6744897501960817  # Phi^-1(0.75)


def thinning_fit(m) -> tuple[np.ndarray, np.ndarray]:
    """(z_m, s_m): h(z) = (exp(-m Phi(z)) - exp(-m)) / (1 - exp(-m)) ~= Phi((z_m - z) / s_m), m > 0."""
    m = np.clip(np.asarray(m, float), 1e-6, 1e6)
    floor = np.exp(-m)

    def z_at(h):
        return ndtri(np.clip(-np.log(floor + (1.0 - floor) * h) / m, 1e-300, 1.0 - 1e-16))

    return z_at(0.5), (z_at(0.25) - z_at(0.75)) / (2.0 * _Q)


def log_miss_probability(mean_dbm, var_db2, m_scans, centre_dbm: float, sd_1_db: float) -> np.ndarray:
    """log P(no scan heard from a block with m_scans expected), broadcast over the arguments."""
    m = np.asarray(m_scans, float)
    z, s = thinning_fit(m)
    tail = log_ndtr((centre_dbm + z * sd_1_db - mean_dbm) / np.sqrt((s * sd_1_db) ** 2 + var_db2))
    return np.logaddexp(-m, np.log1p(-np.exp(-m)) + tail)


def silence_blocks(track_t_s: np.ndarray, track_en: np.ndarray, track_up: np.ndarray, scan_t_s: np.ndarray,
                   interval_s: float, t_until_s: float, block_m: float, max_step_s: float = 2.0):
    """(centres (K, 2) m, up (K,) m, exposure (K,) s) of the silent blocks of one device."""
    t = np.asarray(track_t_s, float)
    if t.size < 2:
        return np.empty((0, 2)), np.empty(0), np.empty(0)
    dt = np.minimum(np.diff(t), max_step_s)  # a telemetry gap is not flown silence
    t, en, up = t[:-1], np.asarray(track_en, float)[:-1], np.asarray(track_up, float)[:-1]
    keep = t <= t_until_s - 0.5 * interval_s
    scans = np.sort(np.asarray(scan_t_s, float))
    if scans.size:
        j = np.searchsorted(scans, t)
        before = np.abs(t - scans[np.clip(j - 1, 0, scans.size - 1)])
        after = np.abs(scans[np.clip(j, 0, scans.size - 1)] - t)
        keep &= np.minimum(before, after) > 0.5 * interval_s
    if not keep.any():
        return np.empty((0, 2)), np.empty(0), np.empty(0)
    dt, en, up = dt[keep], en[keep], up[keep]
    cell = np.floor(en / block_m).astype(np.int64)
    key = (cell[:, 0] - cell[:, 0].min()) * (int(cell[:, 1].max() - cell[:, 1].min()) + 1) + cell[:, 1] - cell[:, 1].min()
    _, inv = np.unique(key, return_inverse=True)
    expo = np.bincount(inv, weights=dt)
    centres = np.stack([np.bincount(inv, weights=dt * en[:, 0]), np.bincount(inv, weights=dt * en[:, 1])], axis=1)
    centres /= expo[:, None]
    mean_up = np.bincount(inv, weights=dt * up) / expo
    return centres, mean_up, expo
