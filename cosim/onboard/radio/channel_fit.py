"""Fitting a log-distance channel with correlated shadowing to surveyed frames.

Model (cosim/sim/radio/channel.py): y = RSSI - EIRP = -L_1m - n * 10 log10(d) + S(x) + F,
S a Gaussian field with covariance sigma_s^2 exp(-h / d_c) over the receiver's
ground position, F independent fast fading sigma_f, plus 1/12 dB^2 of
quantisation to whole dBm.

1. Path loss by truncated-Gaussian maximum likelihood. Frames are only heard
   above the sensitivity, so near it the heard RSSI is biased upwards
   (missing not at random). We keep frames with RSSI >= T = sensitivity +
   width + 2 dB, where the decode probability is ~99 %, and maximise the
   likelihood of a normal truncated at T (truncated regression, as in the
   limited-dependent-variable chapter of Greene, Econometric Analysis):
       log L = sum_i [ log phi((y_i - mu_i)/s) - log s - log(1 - Phi((T - mu_i)/s)) ]
   with mu_i = a - n x_i, x_i = 10 log10 d_i, a = -L_1m. This uses every
   distance, far ones included, without their bias.
2. Shadowing and fast fading by the empirical semivariogram of the residuals
   (Matheron's estimator, gamma(h) = mean (r_i - r_j)^2 / 2 over pairs of one
   device at separation ~h), on frames where truncation is negligible
   (mu_i >= T + 2.5 s). For the model above
       gamma(h) = c0 + c1 (1 - exp(-h / d_c)),  c0 = sigma_f^2 + 1/12,  c1 = sigma_s^2,
   fitted by weighted least squares with Cressie's weights N_h / gamma(h)^2.
   Pairs at lag ~0 (frames of one scan burst) pin the nugget. Differences of
   pairs of one device cancel any per-device offset.
"""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit, minimize
from scipy.spatial.distance import pdist
from scipy.special import log_ndtr

from cosim.errors import UserError

QUANT_VAR_DB2 = 1.0 / 12.0  # variance of rounding to whole dBm
TRUNC_MARGIN_DB = 2.0  # T = sensitivity + width + this
CLEAN_SIGMAS = 2.5  # variogram frames: mu >= T + this * s
MAX_PAIRS_FRAMES = 2500  # per device, for the O(n^2) pair sums (strided subsample above it)


@dataclass(frozen=True)
class ChannelFit:
    exponent: float
    loss_1m_db: float
    total_sigma_db: float  # of y about the path-loss line (shadowing + fading + quantisation)
    shadowing_sigma_db: float
    fast_fading_sigma_db: float
    decorrelation_m: float
    truncation_dbm: float
    n_frames: int
    n_path_loss: int
    n_variogram: int
    variogram_lag_m: list
    variogram_db2: list
    variogram_pairs: list

    def to_dict(self) -> dict:
        return asdict(self)


def _truncated_mle(y, x, t) -> tuple[float, float, float]:
    """MLE of y = a - n x + e, e ~ N(0, s^2), each y_i observed only when y_i >= t_i
    (continuous thresholds). y, x, t (N,) -> (a, n, s)."""
    xm = float(np.mean(x))
    xc = x - xm  # centred: the intercept and slope are then nearly uncorrelated (well-conditioned simplex)
    A = np.stack((np.ones_like(xc), -xc), axis=1)
    coef0, *_ = np.linalg.lstsq(A, y, rcond=None)  # OLS start
    s0 = float(np.std(y - A @ coef0)) or 1.0

    def nll(p):
        b, n, log_s = p
        s = np.exp(log_s)
        mu = b - n * xc
        z = (y - mu) / s
        # -log L_i = z^2/2 + log s + log P(y >= t_i), P(y >= t) = 1 - Phi((t - mu)/s) = Phi((mu - t)/s)
        return float(np.sum(0.5 * z * z + log_s + log_ndtr((mu - t) / s)))

    res = minimize(nll, x0=[coef0[0], coef0[1], np.log(s0)], method="Nelder-Mead",
                   options={"xatol": 1e-7, "fatol": 1e-7, "maxiter": 10000, "maxfev": 20000})
    res = minimize(nll, x0=res.x, method="BFGS")  # polish
    b, n, log_s = res.x
    return float(b + n * xm), float(n), float(np.exp(log_s))


def fit_path_loss(y_db, d_m, truncation_db) -> tuple[float, float, float]:
    """Truncated-normal MLE of y = a - n 10 log10 d + e, e ~ N(0, s^2), observed
    only when y >= truncation_db (scalar or (N,), whole-dB values as y is).
    y_db, d_m (N,) -> (a = -L_1m, n, s)."""
    y = np.asarray(y_db, float)
    t = np.broadcast_to(np.asarray(truncation_db, float), y.shape)
    keep = y >= t
    if keep.sum() < 10:
        raise UserError(f"channel fit: only {int(keep.sum())} frames above the truncation level, need at least 10")
    x = 10.0 * np.log10(np.maximum(np.asarray(d_m, float)[keep], 1.0))
    return _truncated_mle(y[keep], x, t[keep] - 0.5)  # integer y >= T means continuous y >= T - 0.5


def empirical_variogram(residual_db, en_m, group, bin_m: float, max_lag_m: float):
    """Matheron semivariogram over pairs within each group.
    residual_db (N,), en_m (N, 2) m, group (N,) ids -> (lag_m (B,), gamma_db2 (B,), pairs (B,))."""
    nb = int(np.ceil(max_lag_m / bin_m))
    sums = np.zeros(nb)
    counts = np.zeros(nb)
    lag_sums = np.zeros(nb)
    r = np.asarray(residual_db, float)
    en = np.asarray(en_m, float)
    g = np.asarray(group)
    for gid in np.unique(g):
        idx = np.flatnonzero(g == gid)
        if idx.size < 2:
            continue
        if idx.size > MAX_PAIRS_FRAMES:  # keep every k-th run of 64 consecutive frames: bounded cost,
            k = int(np.ceil(idx.size / MAX_PAIRS_FRAMES))  # and bursts / short lags survive
            idx = idx[(np.arange(idx.size) // 64) % k == 0]
        h = pdist(en[idx])
        dr2 = pdist(r[idx, None], "sqeuclidean")
        b = (h / bin_m).astype(np.int64)
        ok = b < nb
        sums += np.bincount(b[ok], weights=dr2[ok], minlength=nb)
        lag_sums += np.bincount(b[ok], weights=h[ok], minlength=nb)
        counts += np.bincount(b[ok], minlength=nb)
    have = counts > 0
    return lag_sums[have] / counts[have], 0.5 * sums[have] / counts[have], counts[have]


def exponential_variogram(h, c0, c1, range_m):
    """gamma(h) = c0 + c1 (1 - exp(-h / range_m)); the nugget c0 applies for h > 0."""
    return c0 + c1 * (1.0 - np.exp(-np.asarray(h) / range_m))


def fit_variogram(lag_m, gamma_db2, pairs, max_range_m: float) -> tuple[float, float, float]:
    """Weighted least squares of exponential_variogram. -> (c0, c1, range_m)."""
    lag, gam, w = map(np.asarray, (lag_m, gamma_db2, pairs))
    if lag.size < 4:
        raise UserError("channel fit: too few residual pairs for a variogram (need frames of one device at many separations)")
    sigma = np.maximum(gam, 1e-6) / np.sqrt(w)  # Cressie (1985): var(gamma_hat) ~ 2 gamma^2 / N_h
    p0 = [max(gam[0], 1e-3), max(gam[-1] - gam[0], 1e-3), max_range_m / 6]
    (c0, c1, rng_m), _ = curve_fit(exponential_variogram, lag, gam, p0=p0, sigma=sigma,
                                   bounds=([0.0, 0.0, 1.0], [np.inf, np.inf, max_range_m]), maxfev=20000)
    return float(c0), float(c1), float(rng_m)


def fit_channel(rssi_dbm, rx_enu, tx_enu, eirp_dbm, device, sensitivity_dbm: float = -90.0,
                loss_curve_width_db: float = 3.0, max_lag_m: float = 400.0, bin_m: float = 5.0) -> ChannelFit:
    """Fit the channel to heard frames.

    rssi_dbm (N,); rx_enu, tx_enu (N, 3) m; eirp_dbm scalar or (N,); device (N,)
    ids grouping frames of one static device; sensitivity and loss-curve width
    of the receiver (dBm, dB)."""
    rssi = np.asarray(rssi_dbm, float)
    rx, tx = np.asarray(rx_enu, float), np.asarray(tx_enu, float)
    d = np.linalg.norm(rx - tx, axis=1)
    eirp = np.broadcast_to(np.asarray(eirp_dbm, float), rssi.shape)
    t_rssi = sensitivity_dbm + loss_curve_width_db + TRUNC_MARGIN_DB
    y = rssi - eirp
    keep_t = rssi >= t_rssi
    a, n, s = fit_path_loss(y, d, t_rssi - eirp)  # truncation is on RSSI: in y it shifts with each EIRP
    mu = a - n * 10.0 * np.log10(np.maximum(d, 1.0))
    clean = (mu + eirp) >= t_rssi + CLEAN_SIGMAS * s
    lag, gam, cnt = empirical_variogram((y - mu)[clean], rx[clean, :2], np.asarray(device)[clean], bin_m, max_lag_m)
    c0, c1, rng_m = fit_variogram(lag, gam, cnt, max_lag_m)
    return ChannelFit(
        exponent=n, loss_1m_db=-a, total_sigma_db=s,
        shadowing_sigma_db=float(np.sqrt(c1)), fast_fading_sigma_db=float(np.sqrt(max(c0 - QUANT_VAR_DB2, 0.0))),
        decorrelation_m=rng_m, truncation_dbm=t_rssi, n_frames=int(rssi.size), n_path_loss=int(keep_t.sum()),
        n_variogram=int(clean.sum()), variogram_lag_m=lag.round(2).tolist(), variogram_db2=gam.round(3).tolist(),
        variogram_pairs=cnt.astype(int).tolist(),
    )


def load_survey_frames(path: str | Path, default_eirp_dbm: float | None = None) -> dict[str, np.ndarray]:
    """Read a frames CSV: t_s, mac, rssi_dbm, east_m, north_m, up_m, device_east_m,
    device_north_m[, device_up_m][, eirp_dbm]. -> arrays; device ids from the device position."""
    path = Path(path)
    need = ("rssi_dbm", "east_m", "north_m", "up_m", "device_east_m", "device_north_m")
    try:
        fh = path.open(newline="")
    except OSError as exc:
        raise UserError(f"frames CSV {path}: {exc.strerror}") from None
    with fh:
        reader = csv.DictReader(fh)
        cols = reader.fieldnames or []
        for c in need:
            if c not in cols:
                raise UserError(f"{path}: frames CSV needs a '{c}' column (has: {', '.join(cols) or 'none'})")
        if "eirp_dbm" not in cols and default_eirp_dbm is None:
            raise UserError(f"{path}: no 'eirp_dbm' column; give the devices' EIRP with --eirp-dbm")
        rows = []
        for line_no, row in enumerate(reader, start=2):
            try:
                rows.append((float(row["rssi_dbm"]), float(row["east_m"]), float(row["north_m"]), float(row["up_m"]),
                             float(row["device_east_m"]), float(row["device_north_m"]), float(row.get("device_up_m") or 0.0),
                             float(row["eirp_dbm"]) if row.get("eirp_dbm") not in (None, "") else float(default_eirp_dbm)))
            except (TypeError, ValueError):
                raise UserError(f"{path}, line {line_no}: not a number in {dict(row)}") from None
    if not rows:
        raise UserError(f"{path}: no frames")
    a = np.array(rows)
    _, device = np.unique(a[:, 4:6], axis=0, return_inverse=True)
    return {"rssi_dbm": a[:, 0], "rx_enu": a[:, 1:4], "tx_enu": a[:, 4:7], "eirp_dbm": a[:, 7], "device": device.ravel()}
