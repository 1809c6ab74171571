"""The 2.4 GHz channel from a phone on the ground to the UAV's sniffer.

Two models with one method, ``receive(device_index, tx_enu, rx_enu, eirp_dbm)
-> (rssi_dbm int (N,), heard bool (N,))``:

``LogDistanceChannel`` (REFERENCE.md "Radio channel"):
    P = EIRP - L_1m - 10 n log10(d / 1 m) + S(x_rx - x_tx) + F        (dBm)
with d the 3-D distance, S a fixed spatially correlated shadowing field per
device (cosim/sim/radio/shadowing.py, exponential autocorrelation), F independent
fast fading per frame, N(0, sigma_f^2) in dB. The driver reports
RSSI = round(10 log10(10^(P/10) + 10^(N0/10))) (signal plus noise floor, whole
dBm). A frame is decoded with probability logistic in P, 10 % at the
sensitivity and 90 % at sensitivity + width (a steep curve, as measured frame
error rates are), and never when the reported RSSI is below the sensitivity.

``EmpiricalChannel``: the paper's simulation: RSSI drawn from the empirical
distribution of a real survey in 20 distance bins over 0-600 m; frame loss from
the survey's arrival rates per bin.

Randomness: each device gets its own generator spawned from the one given, and
each frame consumes the same draws whatever the batch size, so the result does
not depend on how the caller slices time.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import ndtr

from cosim.errors import UserError
from cosim.sim.radio.shadowing import ShadowingField

LN9 = np.log(9.0)  # logistic: 10 % -> 90 % spans 2 ln 9 scale units


@dataclass(frozen=True)
class ChannelParams:
    """Log-distance channel parameters (dB, dBm, m)."""

    exponent: float = 2.2
    loss_1m_db: float = 40.0
    shadowing_sigma_db: float = 5.0
    decorrelation_m: float = 50.0
    fast_fading_sigma_db: float = 2.0
    sensitivity_dbm: float = -90.0
    loss_curve_width_db: float = 3.0  # 10 % -> 90 % decode probability
    noise_floor_dbm: float = -101.0  # 20 MHz thermal + noise figure

    def __post_init__(self):
        checks = (
            ("exponent", 1.5, 6.0), ("loss_1m_db", 0.0, 80.0), ("shadowing_sigma_db", 0.0, 20.0),
            ("decorrelation_m", 0.1, 10000.0), ("fast_fading_sigma_db", 0.0, 20.0),
            ("sensitivity_dbm", -120.0, -40.0), ("loss_curve_width_db", 0.1, 20.0), ("noise_floor_dbm", -130.0, -60.0),
        )
        for name, lo, hi in checks:
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise UserError(f"channel.{name} must be in [{lo}, {hi}], got {v}")
        if self.noise_floor_dbm >= self.sensitivity_dbm:
            raise UserError(f"channel.noise_floor_dbm ({self.noise_floor_dbm}) must be below sensitivity_dbm ({self.sensitivity_dbm})")


# -- pure functions ----------------------------------------------------------

def path_loss_db(d_m, exponent: float, loss_1m_db: float):
    """Log-distance path loss L = L_1m + 10 n log10(d), d clamped to >= 1 m. d_m (N,) -> (N,) dB."""
    return loss_1m_db + 10.0 * exponent * np.log10(np.maximum(d_m, 1.0))


def decode_probability(p_dbm, sensitivity_dbm: float, width_db: float):
    """P(frame decoded | received power p_dbm (N,)) -> (N,): logistic, 10 % at the
    sensitivity, 90 % at sensitivity + width_db."""
    scale = width_db / (2.0 * LN9)
    centre = sensitivity_dbm + 0.5 * width_db
    return 1.0 / (1.0 + np.exp(-(np.asarray(p_dbm) - centre) / scale))


def reported_rssi_dbm(p_dbm, noise_floor_dbm: float) -> np.ndarray:
    """What the driver reports: signal plus noise power, whole dBm. (N,) -> (N,) int."""
    total = 10.0 * np.log10(10.0 ** (np.asarray(p_dbm) / 10.0) + 10.0 ** (noise_floor_dbm / 10.0))
    return np.rint(total).astype(np.int64)


def _as_points(a, n_expected=None) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a.reshape(1, -1)
    if a.shape[1] != 3:
        raise ValueError(f"positions must be (N, 3) ENU metres, got shape {a.shape}")
    if n_expected is not None and a.shape[0] == 1 and n_expected > 1:
        a = np.repeat(a, n_expected, axis=0)
    return a


class LogDistanceChannel:
    """Log-distance path loss + correlated shadowing + fast fading + loss curve.

    params: ChannelParams; area_size_m: (width, height) of the area (kept for
    reference: the shadowing field is defined everywhere); n_devices: one
    shadowing field and one generator per device; rng: the scenario's.
    """

    def __init__(self, params: ChannelParams, area_size_m: tuple[float, float], n_devices: int, rng: np.random.Generator):
        self.params = params
        self.area_size_m = (float(area_size_m[0]), float(area_size_m[1]))
        field_rngs = rng.spawn(n_devices)
        self._frame_rngs = rng.spawn(n_devices)
        self.shadowing = [ShadowingField(params.shadowing_sigma_db, params.decorrelation_m, g) for g in field_rngs]

    @property
    def n_devices(self) -> int:
        return len(self.shadowing)

    def shadowing_db(self, device_index: int, tx_enu, rx_enu) -> np.ndarray:
        """Shadowing (dB) of the link, (N,). It is a map over the receiver's ground
        position relative to the device: for a static device, a fixed map over the
        drone's ground track (same place -> same value); a walking device carries
        its clutter pattern with it."""
        rx = _as_points(rx_enu)
        tx = _as_points(tx_enu, rx.shape[0])
        return self.shadowing[device_index](rx[:, :2] - tx[:, :2])

    def mean_power_dbm(self, device_index: int, tx_enu, rx_enu, eirp_dbm) -> np.ndarray:
        """Received power without fast fading (dBm), (N,): EIRP - L(d) + S."""
        rx = _as_points(rx_enu)
        tx = _as_points(tx_enu, rx.shape[0])
        d = np.linalg.norm(rx - tx, axis=1)
        p = self.params
        return np.asarray(eirp_dbm, dtype=float) - path_loss_db(d, p.exponent, p.loss_1m_db) + self.shadowing_db(device_index, tx, rx)

    def receive(self, device_index: int, tx_enu, rx_enu, eirp_dbm):
        """One draw per frame. tx_enu, rx_enu (N, 3) m; eirp_dbm scalar or (N,).
        -> (rssi_dbm (N,) int64, heard (N,) bool). rssi is what the sniffer would
        report; only frames with heard=True reach it."""
        p = self.params
        mean = self.mean_power_dbm(device_index, tx_enu, rx_enu, eirp_dbm)
        z = self._frame_rngs[device_index].standard_normal((mean.size, 2))  # (fading, decode) per frame
        power = mean + p.fast_fading_sigma_db * z[:, 0]
        rssi = reported_rssi_dbm(power, p.noise_floor_dbm)
        u = ndtr(z[:, 1])  # a uniform from the second normal: keeps one draw pattern per frame
        heard = (u < decode_probability(power, p.sensitivity_dbm, p.loss_curve_width_db)) & (rssi >= p.sensitivity_dbm)
        return rssi, heard


# -- empirical channel -------------------------------------------------------

def load_survey_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a survey CSV with columns distance_m, rssi_dbm and optionally t_s.
    -> {'distance_m': (N,), 'rssi_dbm': (N,), 't_s': (N,) or absent}."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            cols = reader.fieldnames or []
            for need in ("distance_m", "rssi_dbm"):
                if need not in cols:
                    raise UserError(f"{path}: survey CSV needs a '{need}' column (has: {', '.join(cols) or 'none'})")
            has_t = "t_s" in cols
            rows = {"distance_m": [], "rssi_dbm": [], "t_s": []}
            for line_no, row in enumerate(reader, start=2):
                try:
                    values = [float(row[k]) for k in (("distance_m", "rssi_dbm", "t_s") if has_t else
                                                       ("distance_m", "rssi_dbm"))]
                except (TypeError, ValueError):
                    raise UserError(f"{path}, line {line_no}: not a number in {dict(row)}") from None
                if not all(map(math.isfinite, values)):  # float() takes 'nan' and 'inf': no distance is
                    raise UserError(f"{path}, line {line_no}: not a finite number in {dict(row)}")
                for k, v in zip(("distance_m", "rssi_dbm", "t_s"), values):
                    rows[k].append(v)
    except OSError as exc:
        raise UserError(f"survey CSV {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:  # a binary file given as the survey
        raise UserError(f"survey CSV {path}: not a text file ({exc.reason} at byte {exc.start})") from None
    except csv.Error as exc:           # a NUL byte, a runaway quoted field
        raise UserError(f"survey CSV {path}: not a CSV file ({exc})") from None
    if len(rows["distance_m"]) < 20:
        raise UserError(f"{path}: a survey needs at least 20 rows, got {len(rows['distance_m'])}")
    out = {k: np.asarray(v) for k, v in rows.items() if v}
    if np.any(out["distance_m"] < 0):
        raise UserError(f"{path}: negative distance_m")
    return out


class EmpiricalChannel:
    """The paper's empirical channel: RSSI drawn per distance bin from a survey.

    survey: path to the CSV, or a dict as load_survey_csv returns. The range
    [0, max_distance_m) is cut into n_bins bins; an RSSI for a frame at distance
    d is a draw from the survey's values in d's bin. P(heard) per bin is the
    bin's arrival rate 1/mean(t_{i+1} - t_i) relative to the best bin when the
    survey has t_s, else 1 for bins with data; beyond max_distance_m and in
    empty bins nothing is heard. eirp_dbm is ignored: the survey's device sets
    the level (as in the paper).
    """

    def __init__(self, survey, rng: np.random.Generator, n_devices: int = 1, n_bins: int = 20, max_distance_m: float = 600.0):
        data = load_survey_csv(survey) if isinstance(survey, (str, Path)) else {k: np.asarray(v, float) for k, v in survey.items()}
        self.n_bins = int(n_bins)
        self.max_distance_m = float(max_distance_m)
        self.edges_m = np.linspace(0.0, self.max_distance_m, self.n_bins + 1)
        d, r = data["distance_m"], np.rint(data["rssi_dbm"]).astype(np.int64)
        b = self._bin(d)
        keep = b >= 0
        order = np.argsort(b[keep], kind="stable")
        self._values = r[keep][order]  # RSSI sorted by bin
        self.counts = np.bincount(b[keep], minlength=self.n_bins)
        if self.counts.sum() == 0:
            raise UserError(f"survey: no rows within 0-{self.max_distance_m:.0f} m, nothing to draw RSSI from")
        self._start = np.concatenate(([0], np.cumsum(self.counts)[:-1]))
        self.p_heard = self._heard_probability(data, b)
        self._frame_rngs = rng.spawn(n_devices)

    def _bin(self, d_m) -> np.ndarray:
        b = np.floor(np.asarray(d_m, float) / self.max_distance_m * self.n_bins).astype(np.int64)
        return np.where((b >= 0) & (b < self.n_bins), b, -1)

    def _heard_probability(self, data, b) -> np.ndarray:
        has = self.counts > 0
        if "t_s" not in data:
            return has.astype(float)
        t = data["t_s"]
        order = np.argsort(t, kind="stable")
        dt = np.diff(t[order])
        bi = b[order][:-1]
        ok = (bi >= 0) & (dt > 0)
        sums = np.bincount(bi[ok], weights=dt[ok], minlength=self.n_bins)
        n = np.bincount(bi[ok], minlength=self.n_bins)
        rate = np.where(n > 0, n / np.maximum(sums, 1e-12), 0.0)  # 1 / mean interval, per bin
        if rate.max() <= 0:
            return has.astype(float)
        return np.clip(rate / rate.max(), 0.0, 1.0) * has

    def receive(self, device_index: int, tx_enu, rx_enu, eirp_dbm=None):
        """tx_enu, rx_enu (N, 3) m -> (rssi_dbm (N,) int64, heard (N,) bool)."""
        rx = _as_points(rx_enu)
        tx = _as_points(tx_enu, rx.shape[0])
        d = np.linalg.norm(rx - tx, axis=1)
        u = self._frame_rngs[device_index].random((d.size, 2))  # (which sample, heard) per frame
        b = self._bin(d)
        inside = b >= 0
        bb = np.where(inside, b, 0)
        cnt = self.counts[bb]
        idx = self._start[bb] + np.minimum((u[:, 0] * cnt).astype(np.int64), np.maximum(cnt - 1, 0))
        rssi = np.where(inside & (cnt > 0), self._values[np.minimum(idx, max(self._values.size - 1, 0))], -128)
        heard = inside & (cnt > 0) & (u[:, 1] < self.p_heard[bb])
        return rssi.astype(np.int64), heard
