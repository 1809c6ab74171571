"""Where was the drone when it heard a frame? A filterpy Kalman filter over GPS fixes.

GLOBAL_POSITION_INT carries position and velocity at 4-10 Hz with metre-level
position noise and decimetre-level velocity noise (Doppler). Frames arrive at
their own times, between fixes. The filter is a 3-D constant-velocity model in
local ENU (state [e, n, u, ve, vn, vu]), white-noise acceleration process noise
(filterpy `Q_discrete_white_noise`, spectral density `accel_noise_mps2^2`), and
measures position and velocity directly (H = I6).

`position_at(t)` propagates the filtered state of the latest fix at or before t
(or the first fix, backwards, if t precedes it) to t with the CV model: a frame
stamped between fixes is placed on the predicted track instead of at the stale
last fix. `smoothed_position_at(t)` does the same from the RTS-smoothed states
(filterpy `rts_smoother`) for re-placing frames before a re-fit.

Bad fixes (non-finite values, time not increasing) are rejected and counted in
`rejected[reason]`; they never raise.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy import kalman
from filterpy.kalman import KalmanFilter


def cv_transition(dt_s: float) -> np.ndarray:
    """(6,6) constant-velocity transition over dt_s: p' = p + v dt, v' = v."""
    F = np.eye(6)
    F[0:3, 3:6] = np.eye(3) * dt_s
    return F


class NavFilter:
    """Constant-velocity Kalman filter over GPS fixes, with history for RTS smoothing.

    pos_sigma_m: GPS position noise (1-sigma, per axis, m); vel_sigma_mps: velocity
    noise (m/s); accel_noise_mps2: process noise (m/s^2, white acceleration);
    max_history: fixes kept for smoothing (older ones are dropped).
    """

    def __init__(self, pos_sigma_m: float = 2.5, vel_sigma_mps: float = 0.3, accel_noise_mps2: float = 3.0,
                 max_history: int = 20000):
        self.pos_sigma_m = pos_sigma_m
        self.vel_sigma_mps = vel_sigma_mps
        self.accel_noise_mps2 = accel_noise_mps2
        self.max_history = max_history
        self.kf = KalmanFilter(dim_x=6, dim_z=6)
        self.kf.H = np.eye(6)
        self.kf.R = np.diag([pos_sigma_m**2] * 3 + [vel_sigma_mps**2] * 3)
        self.rejected: dict[str, int] = {}
        self._t: list[float] = []  # fix times
        self._xs: list[np.ndarray] = []  # filtered states (6,)
        self._ps: list[np.ndarray] = []  # filtered covariances (6,6)
        self._fs: list[np.ndarray] = []  # transition into each fix
        self._qs: list[np.ndarray] = []  # process noise into each fix
        self._smoothed: np.ndarray | None = None  # cache (k,6), invalidated by add_fix
        self._fq_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}  # fixes come at a steady rate
        self._steady: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}  # (dt, prior P) -> (gain, posterior P)
        self._priors_seen: set[tuple] = set()  # (dt, prior P) met once
        self._pending: list[tuple[float, np.ndarray]] = []  # accepted, not filtered yet
        self._t_last: float | None = None  # the latest accepted fix

    def _reject(self, reason: str) -> bool:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        return False

    def _q(self, dt_s: float) -> np.ndarray:
        # Q for each axis on [p, v] (order_by_dim=False puts positions first, then velocities).
        return Q_discrete_white_noise(dim=2, dt=dt_s, var=self.accel_noise_mps2**2, block_size=3, order_by_dim=False)

    @property
    def n_fixes(self) -> int:
        """Fixes kept for smoothing (at most max_history)."""
        self._filter_pending()
        return len(self._t)

    @property
    def last_fix_t_s(self) -> float | None:
        return self._t_last

    def add_fix(self, t_s: float, enu, vel_enu) -> bool:
        """A GPS fix at t_s: enu (3,) m, vel_enu (3,) m/s. Returns False (and counts why) if rejected.

        Accepted fixes are filtered when a position is next asked for, all in one go: the
        same steps in the same order (the same numbers), but run back to back instead of
        interleaved with the rest of the mission, which is about three times faster."""
        z = np.concatenate([np.asarray(enu, float).ravel(), np.asarray(vel_enu, float).ravel()])
        if z.shape != (6,) or not all(map(math.isfinite, z.tolist())) or not math.isfinite(t_s):
            return self._reject("non_finite")
        if self._t_last is not None and t_s <= self._t_last:
            return self._reject("time_not_increasing")
        self._t_last = float(t_s)
        self._pending.append((self._t_last, z))
        self._smoothed = None
        return True

    def _filter_pending(self) -> None:
        for t_s, z in self._pending:
            self._filter(t_s, z)
        self._pending.clear()

    def _filter(self, t_s: float, z: np.ndarray) -> None:
        if not self._t:
            self.kf.x = z.copy()
            self.kf.P = self.kf.R.copy()
            F, Q = np.eye(6), np.zeros((6, 6))
        else:
            dt = t_s - self._t[-1]
            key = round(dt, 6)
            fq = self._fq_cache.get(key)
            if fq is None:
                if len(self._fq_cache) > 64:
                    self._fq_cache.clear()
                fq = self._fq_cache[key] = (cv_transition(dt), self._q(dt))
            F, Q = fq
            # filterpy's functional predict/update: the same equations as KalmanFilter's
            # methods without their per-call bookkeeping (a fix arrives 5 times a second).
            # The covariance does not depend on the fixes, only on their spacing: at a steady
            # rate it settles, to the last bit, within a few hundred fixes. From the second time
            # a (spacing, prior covariance) comes round, its gain and posterior covariance are
            # the ones filterpy gave, and only the state is stepped, by filterpy's steady-state
            # predict / update (the same state equations): about four times cheaper.
            prior = (key, self.kf.P.tobytes())
            steady = self._steady.get(prior)
            if steady is not None:
                K, P = steady
                x = kalman.predict_steadystate(self.kf.x, F)  # x = F x
                x = kalman.update_steadystate(x, z, K, self.kf.H)  # x = x + K (z - H x)
            else:
                x, P = kalman.predict(self.kf.x, self.kf.P, F, Q)  # x = F x;  P = F P F^T + Q
                if prior in self._priors_seen:  # back to the bit: keep the gain for the next time
                    x, P, _, K, _, _ = kalman.update(x, P, z, self.kf.R, self.kf.H, return_all=True)
                    if len(self._steady) > 64:
                        self._steady.clear()
                    self._steady[prior] = (K, P)
                else:
                    if len(self._priors_seen) > 4096:
                        self._priors_seen.clear()
                    self._priors_seen.add(prior)
                    x, P = kalman.update(x, P, z, self.kf.R, self.kf.H)  # K = P H^T S^-1;  x = x + K (z - H x)
            self.kf.x, self.kf.P = x, P
        self._t.append(t_s)
        self._xs.append(self.kf.x.copy())
        self._ps.append(self.kf.P.copy())
        self._fs.append(F)
        self._qs.append(Q)
        if len(self._t) > self.max_history:
            for lst in (self._t, self._xs, self._ps, self._fs, self._qs):
                del lst[0]

    def _propagate(self, states: list[np.ndarray] | np.ndarray, t_s: float) -> np.ndarray:
        k = bisect.bisect_right(self._t, t_s) - 1  # latest fix at or before t
        k = max(k, 0)
        x = cv_transition(t_s - self._t[k]) @ states[k]
        return x[:3]

    def position_at(self, t_s: float) -> np.ndarray | None:
        """Filtered ENU position (3,) m at t_s, or None before the first fix or for a non-finite t."""
        self._filter_pending()
        if not self._t or not np.isfinite(t_s):
            return None
        return self._propagate(self._xs, float(t_s))

    def velocity_at(self, t_s: float) -> np.ndarray | None:
        """Filtered ENU velocity (3,) m/s at the latest fix at or before t_s."""
        self._filter_pending()
        if not self._t or not np.isfinite(t_s):
            return None
        k = max(bisect.bisect_right(self._t, t_s) - 1, 0)
        return self._xs[k][3:].copy()

    def smooth(self) -> np.ndarray:
        """RTS-smoothed states (k,6) over the kept history (filterpy rts_smoother)."""
        self._filter_pending()
        if self._smoothed is None:
            if len(self._t) < 2:
                self._smoothed = np.array(self._xs).reshape(-1, 6)
            else:
                xs, _, _, _ = self.kf.rts_smoother(np.array(self._xs), np.array(self._ps), Fs=self._fs, Qs=self._qs)
                self._smoothed = xs
        return self._smoothed

    def smoothed_position_at(self, t_s: float) -> np.ndarray | None:
        """RTS-smoothed ENU position (3,) m at t_s (for re-placing frames before a re-fit)."""
        self._filter_pending()
        if not self._t or not np.isfinite(t_s):
            return None
        xs, t = self.smooth(), float(t_s)
        k = bisect.bisect_right(self._t, t) - 1
        if k < 0 or k >= len(self._t) - 1:
            return self._propagate(xs, t)
        # Between two smoothed states: cubic Hermite on positions and velocities.
        h = self._t[k + 1] - self._t[k]
        s = (t - self._t[k]) / h
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        a, b = xs[k], xs[k + 1]
        return h00 * a[:3] + h10 * h * a[3:] + h01 * b[:3] + h11 * h * b[3:]
