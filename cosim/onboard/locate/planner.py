"""The paper's Algorithm 1 (and the appendix's multi-device variants) as a planner.

Inputs are times (vehicle clock), the vehicle's filtered position and measurements
already placed where the drone was; outputs are `Decision`s (circle here / done)
and per-device `Estimate`s. No MAVLink, no simulation, no wall clock.

Flow:
1. `scan_waypoints()` - the initial zig-zag (scan.py), flown as an AUTO mission.
   The scan is over when the last waypoint is reached (within waypoint_accept_m)
   or the mission loop calls `notify_scan_done()`.
2. Then, every time a new measurement arrives once the previous loiter point has
   been reached (within loiter_radius_m + reach_margin_m of its centre), decide():
   sample n* = 350 random candidates (+ a few near the current estimate), take the
   GP posterior (Eqs. GPmean, GPvariance), go to the EI argmax (Eq. EI_gauss).
   Measurements heard in transit are added to the GP but trigger nothing.
3. The estimate is the argmax of the posterior mean over the candidates and the
   observed points (clipped to the area); a device is located when, at k_stable
   successive decisions with new data, EI's next point lies within
   exploit_radius_m of the estimate (the paper's "final phase is an exploitation
   phase") and those k_stable estimates stay within delta_m (stop_rule.py).
   budget_s, counted from the first input (or from `start_budget(t)`: a launch), ends everything.
4. Optional: fit_hyperparams re-fits (l, sigma, sigma_f) by ML for a device every
   fit_every new points once it has fit_min_n; replace_positions() re-places all
   frames (e.g. on the RTS-smoothed track) and re-factorises.

Additions beyond the paper, each named by a parameter:
- wait_timeout_s: if no frame arrives for that long after reaching a loiter point,
  decide again without new data, away from the silent point (the paper waits).
- no data at all after the scan: fly to the candidate farthest from the track so far.
- max_transit_s: a loiter point not reached in that time (wind, geofence) counts as
  reached, so the search cannot stall.
- n_local_candidates: extra candidates near the current estimate sharpen the
  argmax beyond the ~50 m spacing of 350 random points (set 0 for the paper's).
- min_measurements_to_stop: a device is not declared located on fewer points.
- ei_xi_db: EI's exploration margin xi (Brochu et al. 2010); 0 = the paper.
- silence_dbm, silence_s (None = the paper: silence is ignored): the paper notes the
  data are missing not at random - frames go missing far from the phone. Silence is
  data the GP can take as a censored reading: for every silence_s the drone flies
  without a frame from a device, it adds one pseudo-measurement of silence_dbm (the
  receiver's sensitivity) at the drone's position to that device's GP. Places flown
  and found silent then look weak, not "average", so EI stops sending the drone back
  to them and the argmax of the mean stays where frames were heard. Unflown ground
  keeps the prior. Pseudo-measurements count as data for the GP and the stop rule's
  "new data", not for min_measurements_to_stop or n_measurements().
- exploit_radius_m: the stop rule also asks that EI exploit the estimate. Without
  it a device heard only from afar keeps its estimate pinned at the best point
  flown (estimates "stable" 300 m off) while the drone serves other devices.

Several devices: one GP per MAC (always). multi="single": one target (the first
allowed MAC, else the MAC heard most often when the search starts). "sequential":
locate targets one after the other, the scan done once, data from all devices kept
(appendix). "max": EI on the max-aggregated posterior over F, the devices not yet
located (appendix); the GPs are each centred on their own data, so the aggregation
compares RSSI relative to each device's own level, and mu+ is the largest centred
posterior mean at any device's observed points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from cosim.errors import UserError
from cosim.onboard.locate import acquisition as acq
from cosim.onboard.locate.area import Area
from cosim.onboard.locate.gp import FitBounds, GaussianProcess, Hyper, fit_hyperparameters
from cosim.onboard.locate.scan import scan_waypoints as _scan_waypoints
from cosim.onboard.locate.stop_rule import is_stable

__all__ = ["Area", "PlannerParams", "Decision", "Estimate", "Planner"]


@dataclass(frozen=True)
class PlannerParams:
    """Planner configuration; the defaults are the paper's where it gives them.

    lengthscale: the kernel l; in the paper's units (area's longer side = 1) when
    lengthscale_scaled, else metres. sigma_noise, sigma_f: dB. prior_mean_dbm:
    None = centre on the running mean of each device's data (gp.py).
    Not the paper's (it gives no number or leaves it open): k_stable, delta_m,
    min_measurements_to_stop and silence_dbm/silence_s were chosen on the closed-loop
    co-simulation across shipped and unseen scenarios (docs/benchmarks.md, the localisation study);
    silence_dbm=None is the paper's handling of silence (ignored).
    """

    n_init: int = 2
    n_candidates: int = 350
    lengthscale: float = 0.2
    lengthscale_scaled: bool = True
    sigma_noise: float = 4.47
    sigma_f: float = 3.32
    prior_mean_dbm: float | None = None
    delta_m: float = 25.0
    k_stable: int = 10
    min_measurements_to_stop: int = 60
    loiter_radius_m: float = 60.0
    reach_margin_m: float = 20.0
    waypoint_accept_m: float = 80.0
    budget_s: float = 1800.0
    multi: Literal["single", "sequential", "max"] = "single"
    macs: tuple[str, ...] | None = None
    fit_hyperparams: bool = False
    fit_min_n: int = 30
    fit_every: int = 10
    n_local_candidates: int = 64
    local_radius_m: float = 100.0
    wait_timeout_s: float = 90.0
    exploit_radius_m: float = 60.0
    max_transit_s: float = 300.0
    ei_xi_db: float = 0.0
    outside_margin_m: float = 200.0
    silence_dbm: float | None = -90.0
    silence_s: float = 20.0

    def __post_init__(self):
        def bad(key, why):
            raise UserError(f"planner.{key} {why}, got {getattr(self, key)!r}")

        for key in ("lengthscale", "sigma_noise", "sigma_f", "delta_m", "loiter_radius_m", "budget_s",
                    "waypoint_accept_m", "local_radius_m", "wait_timeout_s", "exploit_radius_m", "max_transit_s",
                    "silence_s"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                bad(key, "must be a finite number > 0")
        for key in ("reach_margin_m", "outside_margin_m", "ei_xi_db"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                bad(key, "must be a finite number >= 0")
        for key, lo in (("n_init", 0), ("n_candidates", 1), ("k_stable", 1), ("min_measurements_to_stop", 1),
                        ("fit_min_n", 3), ("fit_every", 1), ("n_local_candidates", 0)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                bad(key, f"must be an integer >= {lo}")
        if self.multi not in ("single", "sequential", "max"):
            bad("multi", "must be one of 'single', 'sequential', 'max'")
        if self.silence_dbm is not None and (isinstance(self.silence_dbm, bool) or not isinstance(
                self.silence_dbm, (int, float)) or not np.isfinite(self.silence_dbm)):
            bad("silence_dbm", "must be a finite dBm level or null")
        if self.prior_mean_dbm is not None and not np.isfinite(self.prior_mean_dbm):
            bad("prior_mean_dbm", "must be a finite dBm level or null")
        if self.macs is not None:
            if isinstance(self.macs, str) or len(self.macs) == 0 or not all(isinstance(m, str) for m in self.macs):
                bad("macs", "must be a non-empty list of MAC strings or null")


@dataclass(frozen=True)
class Decision:
    """kind "circle": fly to center_en (east, north m) and circle at radius_m.
    kind "done": stop searching; reason "converged" | "budget".
    reason for "circle": "ei" | "explore" (no data yet) | "timeout" (silent loiter point)."""

    kind: Literal["circle", "done"]
    t_s: float
    center_en: tuple[float, float] | None = None
    radius_m: float | None = None
    reason: str = ""
    mac: str | None = None  # the device the decision serves ("single"/"sequential")


@dataclass(frozen=True)
class Estimate:
    """Where a device is believed to be, at t_s (s): east_m, north_m; from n_measurements.
    region_m2, region_polygon_en: its 90 % credible region, where the model gives one."""

    t_s: float
    east_m: float
    north_m: float
    n_measurements: int
    converged: bool
    peak_rssi_dbm: float = float("nan")  # posterior mean at the estimate
    region_m2: float | None = None
    region_polygon_en: tuple[tuple[float, float], ...] | None = None


@dataclass
class _Device:
    gp: GaussianProcess
    history: list[tuple[float, float]] = field(default_factory=list)  # every estimate from new data
    streak: list[tuple[float, float]] = field(default_factory=list)  # estimates while EI exploits them
    streak_n: int = -1
    n_at_last_estimate: int = 0
    n_at_last_fit: int = 0
    located: bool = False
    last_meas_t_s: float = -np.inf
    quiet_since_t_s: float = -np.inf  # last real frame or pseudo-measurement (silence_s)
    n_real: int = 0  # frames heard (gp.n also counts pseudo-measurements)
    t_s: list[float] = field(default_factory=list)  # measurement times, to re-place frames


class Planner:
    """GP-EI locator (Algorithm 1). See the module docstring."""

    def __init__(self, area: Area, params: PlannerParams, rng: np.random.Generator,
                 model_factory: Callable[[Hyper, float | None], GaussianProcess] | None = None):
        """model_factory(hyper, prior_mean_dbm) makes each device's surrogate; default the
        paper's GaussianProcess. A replacement needs add, posterior, mean_at_data, set_hyper,
        set_positions, x, y, n, centre_dbm, hyper (the planner only reads the posterior through
        posterior(points) -> (mean, var))."""
        if not isinstance(area, Area):
            raise UserError(f"planner area must be an Area(width_m, height_m), got {area!r}")
        self.area = area
        self.params = params
        self.rng = rng
        l_m = params.lengthscale * area.side_m if params.lengthscale_scaled else params.lengthscale
        self.hyper = Hyper(float(l_m), float(params.sigma_noise), float(params.sigma_f))
        self._model_factory = model_factory or GaussianProcess
        self.estimates: dict[str, Estimate] = {}
        self.rejected: dict[str, int] = {}
        self.decisions: list[Decision] = []
        self._devices: dict[str, _Device] = {}
        self._waypoints = _scan_waypoints(area, params.n_init)
        self._wp_index = 0
        self._phase = "scan"
        self._t0: float | None = None
        self._t_pos = -np.inf
        self._t_meas = -np.inf
        self._t_decide = -np.inf
        self._pos: tuple[float, float] | None = None
        self._track: list[tuple[float, float]] = []  # positions every ~25 m, for the no-data fallback
        self._center: tuple[float, float] | None = None
        self._radius = float(params.loiter_radius_m)
        self._t_reached: float | None = None
        self._t_circle = -np.inf  # when the current loiter point was chosen
        self._fresh: set[str] = set()  # MACs heard since the current point was reached
        self._target: str | None = None  # "single"/"sequential"
        self._done: Decision | None = None
        # (t_s, e, n) every silence_s: silent ground for any device not heard yet
        self._silent_log: list[tuple[float, float, float]] = []
        self._t_silent_log = -np.inf

    # ------------------------------------------------------------ inputs
    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def _start_clock(self, t_s: float) -> None:
        if self._t0 is None:
            self._t0 = t_s

    def start_budget(self, t_s: float) -> None:
        """Count budget_s from t_s (s) instead of the first input: a ground start's launch (the
        aircraft waited, disarmed, for as long as it took to arm it)."""
        self._t0 = float(t_s)

    def scan_waypoints(self) -> list[tuple[float, float]]:
        """The initial scan, (east_m, north_m) NW corner first; issue it as an AUTO mission."""
        return list(self._waypoints)

    @property
    def phase(self) -> str:
        """"scan" | "search" | "done"."""
        return self._phase

    def notify_scan_done(self, t_s: float) -> None:
        """The autopilot reports the scan mission complete (alternative to waypoint tracking)."""
        if self._phase == "scan":
            self._phase = "search"

    def on_position(self, t_s: float, east_m: float, north_m: float, up_m: float | None = None) -> None:
        """The vehicle's filtered position at t_s (s), ENU m (up_m: height above home). Frequent."""
        if not (math.isfinite(t_s) and math.isfinite(east_m) and math.isfinite(north_m)):
            return self._reject("position_non_finite")
        if t_s < self._t_pos:
            return self._reject("position_time_backwards")
        if not self.area.contains(east_m, north_m, self.params.outside_margin_m):
            return self._reject("position_outside_area")
        self._start_clock(t_s)
        self._t_pos = t_s
        self._pos = (float(east_m), float(north_m))
        if not self._track or math.hypot(east_m - self._track[-1][0], north_m - self._track[-1][1]) >= 25.0:
            self._track.append(self._pos)
        if self._phase == "scan" and self._wp_index < len(self._waypoints):
            wp = self._waypoints[self._wp_index]
            if math.hypot(east_m - wp[0], north_m - wp[1]) <= self.params.waypoint_accept_m:
                self._wp_index += 1
                if self._wp_index == len(self._waypoints):
                    self._phase = "search"
        if self.params.silence_dbm is not None and self._phase != "done":
            self._record_silence(t_s)
        if self._center is not None and self._t_reached is None:
            d = math.hypot(east_m - self._center[0], north_m - self._center[1])
            if d <= self._radius + self.params.reach_margin_m:
                self._t_reached = t_s

    def on_flight_state(self, **state) -> None:
        """Wind, energy and home as the mission knows them (a planner that costs loiters reads them)."""

    def on_measurement(self, t_s: float, mac: str, rssi_dbm: float, east_m: float, north_m: float,
                       up_m: float | None = None) -> None:
        """A frame from `mac` with rssi_dbm, heard at t_s where the drone was (east_m, north_m, up_m)."""
        accepted = self._accept_measurement(t_s, mac, rssi_dbm, east_m, north_m)
        if accepted is not None:
            self._store_measurement(mac, *accepted, up_m)
            if self._t_reached is not None and accepted[0] >= self._t_reached:
                self._fresh.add(mac)

    def _accept_measurement(self, t_s, mac, rssi_dbm, east_m, north_m):
        """(t_s, rssi_dbm, east_m, north_m) as floats, or None (counted in `rejected`)."""
        if not isinstance(mac, str) or not mac:
            return self._reject("mac_invalid")
        try:
            vals = np.array([t_s, rssi_dbm, east_m, north_m], dtype=float)
        except (TypeError, ValueError):
            return self._reject("measurement_not_numeric")
        if not np.isfinite(vals[0]):
            return self._reject("measurement_time_non_finite")
        if not np.isfinite(vals[1]):
            return self._reject("rssi_non_finite")
        if not np.all(np.isfinite(vals[2:])):
            return self._reject("measurement_position_non_finite")
        t_s, rssi_dbm, east_m, north_m = (float(v) for v in vals)
        if t_s < self._t_meas:
            return self._reject("measurement_time_backwards")
        if not self.area.contains(east_m, north_m, self.params.outside_margin_m):
            return self._reject("measurement_outside_area")
        if self.params.macs is not None and mac not in self.params.macs:
            return self._reject("mac_not_in_list")
        self._start_clock(t_s)
        self._t_meas = t_s
        return t_s, rssi_dbm, east_m, north_m

    def _store_measurement(self, mac: str, t_s: float, rssi_dbm: float, east_m: float, north_m: float,
                           up_m: float | None) -> None:
        dev = self._devices.get(mac)
        if dev is None:
            dev = self._devices[mac] = _Device(self._model_factory(self.hyper, self.params.prior_mean_dbm))
            if self.params.silence_dbm is not None:
                # All the time flown before this device's first frame was silent for it.
                for ts, e, n in self._silent_log:
                    if ts <= t_s - self.params.silence_s:
                        self._add_pseudo(dev, ts, e, n)
        dev.gp.add((east_m, north_m), rssi_dbm)
        dev.t_s.append(t_s)
        dev.last_meas_t_s = t_s
        dev.quiet_since_t_s = t_s
        dev.n_real += 1

    def _add_pseudo(self, dev: _Device, t_s: float, east_m: float, north_m: float) -> None:
        """One censored reading: silence_dbm at (east_m, north_m), heard nothing for silence_s."""
        dev.gp.add((east_m, north_m), float(self.params.silence_dbm))
        dev.t_s.append(t_s)
        dev.quiet_since_t_s = t_s

    def _record_silence(self, t_s: float) -> None:
        """Silence as data (see silence_dbm): a pseudo-measurement every silence_s without a frame."""
        e, n = self._pos
        step = self.params.silence_s
        if t_s - self._t_silent_log >= step and (not self._silent_log or t_s > self._silent_log[-1][0]):
            self._silent_log.append((t_s, e, n))
            self._t_silent_log = t_s
        for dev in self._devices.values():
            if not dev.located and t_s - dev.quiet_since_t_s >= step:
                self._add_pseudo(dev, t_s, e, n)

    # ------------------------------------------------------------ decisions
    def _open(self) -> list[str]:
        """F: devices with data not yet located (allow-list order, else most data first)."""
        macs = [m for m, d in self._devices.items() if not d.located and d.n_real > 0]
        if self.params.macs is not None:
            order = {m: i for i, m in enumerate(self.params.macs)}
            return sorted(macs, key=lambda m: order[m])
        return sorted(macs, key=lambda m: -self._devices[m].n_real)

    def _active(self) -> list[str]:
        """The devices the next decision serves."""
        if self.params.multi == "max":
            return self._open()
        if self._target is not None and self._devices[self._target].located:
            if self.params.multi == "single":
                return []
            self._target = None
        if self._target is None:
            f = self._open()
            self._target = f[0] if f else None
        return [self._target] if self._target is not None else []

    def _finish(self, t_s: float, reason: str) -> Decision:
        self._phase = "done"
        self._done = Decision("done", t_s, reason=reason)
        self.decisions.append(self._done)
        return self._done

    def _all_located(self) -> bool:
        if self.params.multi == "single":
            return self._target is not None and self._devices[self._target].located
        if self.params.macs is not None:
            return all(m in self._devices and self._devices[m].located for m in self.params.macs)
        return bool(self._devices) and all(d.located for d in self._devices.values())

    def decide(self, t_s: float) -> Decision | None:
        """None = keep going; else a circle or done Decision (done repeats once reached)."""
        if not math.isfinite(t_s):
            self._reject("decide_time_non_finite")
            return None
        if t_s < self._t_decide:
            self._reject("decide_time_backwards")
            return None
        self._t_decide = t_s
        if self._done is not None:
            return self._done
        self._start_clock(t_s)
        if t_s - self._t0 >= self.params.budget_s:
            return self._finish(t_s, "budget")
        if self._phase == "scan":
            return None
        timeout = False
        if self._center is not None:
            if self._t_reached is None:
                if t_s - self._t_circle < self.params.max_transit_s:
                    return None
                self._t_reached = t_s  # never got there (wind, geofence): act as if it had
            if not (self._fresh & set(self._active())):
                if t_s - self._t_reached < self.params.wait_timeout_s:
                    return None
                timeout = True
        return self._decide_now(t_s, timeout)

    def _candidates(self, active: list[str]) -> np.ndarray:
        a, p = self.area, self.params
        parts = [acq.uniform_candidates(self.rng, a.width_m, a.height_m, p.n_candidates)]
        if p.n_local_candidates:
            for mac in active:
                est = self.estimates.get(mac)
                if est is not None:
                    parts.append(acq.local_candidates(self.rng, (est.east_m, est.north_m), p.local_radius_m,
                                                      p.n_local_candidates, a.width_m, a.height_m))
        return np.vstack(parts)

    def _maybe_refit(self, dev: _Device) -> None:
        p = self.params
        n = dev.gp.n
        if not p.fit_hyperparams or n < p.fit_min_n or n - dev.n_at_last_fit < p.fit_every:
            return
        side = self.area.side_m
        bounds = FitBounds(lengthscale_m=(0.02 * side, 2.0 * side), sigma_noise=(0.5, 20.0), sigma_f=(0.5, 30.0))
        yc = dev.gp.y - dev.gp.centre_dbm
        hyper, _ = fit_hyperparameters(dev.gp.x, yc, self.rng, bounds, n_starts=2, start=dev.gp.hyper)
        dev.gp.set_hyper(hyper)
        dev.n_at_last_fit = n

    def _update_estimate(self, mac: str, t_s: float, cands: np.ndarray, mean: np.ndarray) -> None:
        """Estimate = argmax of the posterior mean over candidates and observed points."""
        dev = self._devices[mac]
        m_data = dev.gp.mean_at_data()
        if m_data.size and m_data.max() > mean.max():
            i = int(np.argmax(m_data))
            e, n, peak = dev.gp.x[i, 0], dev.gp.x[i, 1], m_data[i]
        else:
            i = int(np.argmax(mean))
            e, n, peak = cands[i, 0], cands[i, 1], mean[i]
        # The device is in the area: an observed point flown outside it (loiters overhang the
        # edges) is clipped to the edge.
        e, n = (float(v) for v in self.area.clip(np.array([e, n])))
        if dev.gp.n > dev.n_at_last_estimate:  # only estimates from new data count towards the stop rule
            dev.history.append((float(e), float(n)))
            dev.n_at_last_estimate = dev.gp.n
            self.estimates[mac] = Estimate(float(t_s), float(e), float(n), dev.n_real, False, float(peak))
        elif mac not in self.estimates:
            self.estimates[mac] = Estimate(float(t_s), float(e), float(n), dev.n_real, False, float(peak))

    def _exploits(self, mac: str, choice: np.ndarray) -> bool:
        est = self.estimates[mac]
        return bool(np.hypot(choice[0] - est.east_m, choice[1] - est.north_m) <= self.params.exploit_radius_m)

    def _check_located(self, mac: str, choice: np.ndarray, active: list[str]) -> bool:
        """Stop rule: EI exploits the estimate (next point within exploit_radius_m of it) at
        k_stable successive decisions with new data, those estimates within delta_m, enough data.

        "Successive" skips decisions that exploit another active device ("max"): only
        exploration (a point near no active device's estimate) breaks the streak."""
        dev, p = self._devices[mac], self.params
        est = self.estimates[mac]
        if dev.located:
            return False
        if not self._exploits(mac, choice):
            if not any(self._exploits(m, choice) for m in active):
                dev.streak.clear()  # exploring: the search is not in its final phase
            return False
        if dev.streak_n != dev.gp.n:  # one entry per decision with new data
            dev.streak.append((est.east_m, est.north_m))
            dev.streak_n = dev.gp.n
        if dev.n_real < p.min_measurements_to_stop or not is_stable(np.array(dev.streak), p.k_stable, p.delta_m):
            return False
        dev.located = True
        self.estimates[mac] = Estimate(est.t_s, est.east_m, est.north_m, est.n_measurements, True, est.peak_rssi_dbm)
        return True

    def _ei_choice(self, active: list[str], posts: dict, cands: np.ndarray, timeout: bool) -> np.ndarray:
        """EI argmax (2,) over the candidates; aggregated with max over the active devices."""
        means, stds, best = [], [], -np.inf
        for mac in active:
            dev, (mean, var) = self._devices[mac], posts[mac]
            c = dev.gp.centre_dbm
            means.append(mean - c)
            stds.append(np.sqrt(var))
            best = max(best, float(dev.gp.mean_at_data().max()) - c)  # mu+ over observed points
        mu, sd = (means[0], stds[0]) if len(active) == 1 else acq.aggregate_max(means, stds)
        ei = acq.expected_improvement(mu, sd, best, self.params.ei_xi_db)
        if timeout and self._center is not None:
            # Silence at this point is information the GP cannot take: look elsewhere.
            far = np.hypot(cands[:, 0] - self._center[0], cands[:, 1] - self._center[1]) > 2 * self.params.loiter_radius_m
            ei = np.where(far, ei, -1.0)
        return cands[int(np.argmax(ei))]

    def _circle(self, t_s: float, center, reason: str, mac: str | None, radius_m: float | None = None) -> Decision:
        c = (float(center[0]), float(center[1]))
        self._radius = float(radius_m or self.params.loiter_radius_m)
        self._center, self._t_reached, self._t_circle = c, None, float(t_s)
        if self._pos is not None and np.hypot(self._pos[0] - c[0], self._pos[1] - c[1]) <= (
                self._radius + self.params.reach_margin_m):
            self._t_reached = t_s
        self._fresh = set()
        d = Decision("circle", float(t_s), c, self._radius, reason, mac)
        self.decisions.append(d)
        return d

    def _decide_now(self, t_s: float, timeout: bool) -> Decision:
        # Loops only when a device was just located: the next target is served at once.
        for _ in range(len(self._devices) + 1):
            active = self._active()
            if not active:
                break
            cands = self._candidates(active)
            posts = {}
            for mac in active:
                dev = self._devices[mac]
                self._maybe_refit(dev)
                posts[mac] = dev.gp.posterior(cands)
                self._update_estimate(mac, t_s, cands, posts[mac].mean)
            choice = self._ei_choice(active, posts, cands, timeout)
            located = [m for m in active if self._check_located(m, choice, active)]
            if not located:
                mac = active[0] if self.params.multi != "max" else None
                return self._circle(t_s, choice, "timeout" if timeout else "ei", mac)
            if self._all_located():
                return self._finish(t_s, "converged")
        if self._all_located():
            return self._finish(t_s, "converged")
        return self._explore(t_s)

    def _explore(self, t_s: float) -> Decision:
        """No usable data: go to the candidate farthest from everywhere flown so far."""
        cands = acq.uniform_candidates(self.rng, self.area.width_m, self.area.height_m, self.params.n_candidates)
        if self._track:
            tr = np.asarray(self._track)
            d2 = ((cands[:, None, :] - tr[None, :, :]) ** 2).sum(-1).min(axis=1)
            i = int(np.argmax(d2))
        else:
            i = 0
        return self._circle(t_s, cands[i], "explore", None)

    def replace_positions(self, position_at: Callable[[float], object]) -> int:
        """Re-place every measurement at position_at(t_s) -> (east, north, ...) or None (keep),
        e.g. NavFilter.smoothed_position_at, and re-factorise each GP. Returns how many moved."""
        moved = 0
        for dev in self._devices.values():
            x = dev.gp.x.copy()
            for i, t in enumerate(dev.t_s):
                p = position_at(t)
                if p is not None and np.all(np.isfinite(np.asarray(p, float)[:2])):
                    x[i] = np.asarray(p, float)[:2]
                    moved += 1
            dev.gp.set_positions(x)
        return moved

    # ------------------------------------------------------------ outputs
    def posterior_maps(self, mac: str, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean (m,) dBm and std (m,) dB of device `mac` at grid (m,2) east, north m."""
        if mac not in self._devices:
            raise UserError(f"no measurements from device {mac!r}; known: {sorted(self._devices)}")
        mean, var = self._devices[mac].gp.posterior(np.asarray(grid, float).reshape(-1, 2))
        return mean, np.sqrt(var)

    def device_macs(self) -> list[str]:
        """MACs with at least one accepted measurement."""
        return list(self._devices)

    def n_measurements(self, mac: str) -> int:
        """Frames heard from `mac` in its GP (pseudo-measurements of silence not counted)."""
        return self._devices[mac].n_real if mac in self._devices else 0

    def n_pseudo(self, mac: str) -> int:
        """Pseudo-measurements of silence in the GP of `mac` (silence_dbm)."""
        return self._devices[mac].gp.n - self._devices[mac].n_real if mac in self._devices else 0
