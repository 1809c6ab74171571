"""The Bayesian planner (`planner.method: bayes`): loiters that buy the most certainty per second.

It keeps the paper planner's skeleton (planner.py: the zig-zag scan, a
decision at every new frame once the last loiter point is reached, the wait
timeout, the transit limit, the budget, the no-data fallback) and replaces
the model, the acquisition and the stop rule:

- model: one `DevicePosterior` per device (bayes.py), frames heard plus the
  silence of every block flown since the search began, counted from the
  device's own probe rhythm (rhythm.py, silence.py). The estimate is the
  posterior's geometric median: the point that minimises the expected
  distance to the phone, which is the error a search team walks (the mean
  would minimise the squared error; the MAP follows one cell's noise).
  Estimates run from the first frame, through the scan.
- acquisition: for candidate loiters (centres drawn from the posteriors of the
  open devices, on a ring round each estimate and uniformly over the area;
  radii a few multiples of the loiter radius), what the loiter is expected to
  teach (information.py), divided by the seconds to fly there in the
  estimated wind (energy.py's wind triangle; upwind legs are slow) and to
  stay: once round, or until the first frame is expected when that is later,
  at most the wait timeout (a circle where the phone cannot be heard holds the
  drone for the whole wait). What it teaches (`acquisition`, default
  `staged`): the expected information gain while the device's 90 % region is
  wider than stage_m2, the expected reduction of the position variance after.
  The variance alone, while the posterior is spread over the area, is
  dominated by far places of little weight, and ruling those out by silence
  outscores going back to where the phone was heard; the information alone
  is blind to the size of a posterior that is one blob. `distance` scores
  the expected fall of the posterior's mean distance to its centre, a first
  moment between the two. Several devices: the gains add, each variance or
  distance reduction relative to the device's own.
  A candidate from which the way home would break the battery reserve is
  never chosen.
- stop rule: a device is located when its 90 % credible region is smaller
  than region_m2 (and at least min_frames frames were heard from it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from cosim.errors import UserError
from cosim.onboard.energy import leg, leg_energy_wh
from cosim.onboard.locate import acquisition as acq
from cosim.onboard.locate.area import Area
from cosim.onboard.locate.bayes import DevicePosterior, Grid, PosteriorView
from cosim.onboard.locate.information import (POINTS, circle_points, expected_distance_reduction, expected_information,
                                              expected_variance_reduction, expected_wait, heard_fraction,
                                              mean_distance, pairwise_distances, predicted_power)
from cosim.onboard.locate.planner import Decision, Estimate, Planner, PlannerParams
from cosim.onboard.locate.radio_model import RadioModel
from cosim.onboard.locate.rhythm import ProbeRhythm
from cosim.onboard.locate.silence import silence_blocks

ACQUISITIONS = ("staged", "variance", "information", "distance")


@dataclass(frozen=True)
class BayesParams:
    """The Bayesian locator's settings (see the module docstring).

    radio: the onboard radio beliefs. region_m2: the stop size of the 90 % region.
    radius_factors: candidate radii as multiples of the scenario's loiter radius.
    block_m: the silence lattice (default: the shadowing's decorrelation distance, at
    least 20 m). rhythm_prior_s: the probe interval assumed before the frames tell it.
    estimate_every_s: how often an estimate is refreshed between decisions.
    """

    radio: RadioModel = field(default_factory=RadioModel)
    region_m2: float = 15000.0
    min_frames: int = 10
    margin_m: float = 100.0
    margin_prior: float = 0.25
    radius_factors: tuple[float, ...] = (1.0, 1.6, 2.5)
    n_particles: int = 32
    n_posterior_centres: int = 16
    n_random_centres: int = 8
    ring_centres: int = 8  # candidate centres on a ring around each open device's estimate
    rhythm_prior_s: float = 30.0
    block_m: float | None = None
    estimate_every_s: float = 10.0
    acquisition: str = "staged"  # staged | variance (m^2) | information (nats) | distance (m), per second
    stage_m2: float = 50000.0  # staged: information while the 90 % region is larger, variance after
    home_factor: float = 1.5  # as ReserveRule: the way home costs more than cruise
    margin_s: float = 60.0

    def __post_init__(self):
        def bad(key, why):
            raise UserError(f"planner.bayes.{key} {why}, got {getattr(self, key)!r}")

        for key in ("region_m2", "margin_m", "rhythm_prior_s", "estimate_every_s", "home_factor"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                bad(key, "must be a finite number > 0")
        if self.acquisition not in ACQUISITIONS:
            bad("acquisition", f"must be one of {', '.join(ACQUISITIONS)}")
        if not 0 < self.margin_prior <= 1:
            bad("margin_prior", "must be in (0, 1]")
        if not self.radius_factors or any(isinstance(f, bool) or not (isinstance(f, (int, float)) and 1.0 <= f <= 10.0)
                                          for f in self.radius_factors):
            bad("radius_factors", "must be a non-empty list of factors in [1, 10]")
        for key, lo in (("min_frames", 1), ("n_particles", 4), ("n_posterior_centres", 1), ("n_random_centres", 0), ("ring_centres", 0)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                bad(key, f"must be an integer >= {lo}")
        if self.block_m is not None and not (isinstance(self.block_m, (int, float)) and self.block_m > 0):
            bad("block_m", "must be a length > 0 or null")


@dataclass
class _BayesDevice:
    posterior: DevicePosterior
    rhythm: ProbeRhythm
    frames: list[tuple[float, float, float, float, float]] = field(default_factory=list)  # t, rssi, e, n, up
    located: bool = False
    view: PosteriorView | None = None
    view_key: int | None = None  # the frames it was evaluated on
    estimate_view: PosteriorView | None = None  # the posterior the current estimate was read from
    t_region_below_s: float | None = None  # first time the 90 % region was below region_m2

    @property
    def n_real(self) -> int:
        return len(self.frames)


class BayesPlanner(Planner):
    """See the module docstring. The interface is the paper planner's, plus `on_flight_state`."""

    def __init__(self, area: Area, params: PlannerParams, rng: np.random.Generator, bayes: BayesParams | None = None):
        # The paper planner's silence pseudo-measurements are its own; this model has silence built in.
        super().__init__(area, replace(params, silence_dbm=None), rng)
        self.bayes = bayes or BayesParams()
        m = self.bayes.radio
        self.grid = Grid.covering(area, self.bayes.margin_m)
        self.block_m = self.bayes.block_m or max(20.0, m.decorrelation_m)
        self._tt: list[float] = []
        self._te: list[float] = []
        self._tn: list[float] = []
        self._tu: list[float] = []
        self._up = 80.0
        self._flight: dict = {}
        self._t_estimate: dict[str, float] = {}

    # ------------------------------------------------------------ inputs
    def on_position(self, t_s: float, east_m: float, north_m: float, up_m: float | None = None) -> None:
        before = self._t_pos
        super().on_position(t_s, east_m, north_m, up_m)
        if self._t_pos == t_s and (before != t_s or not self._tt):
            if up_m is not None and math.isfinite(up_m):
                self._up = float(up_m)
            self._tt.append(float(t_s))
            self._te.append(float(east_m))
            self._tn.append(float(north_m))
            self._tu.append(self._up)

    def on_flight_state(self, *, wind_en=None, airspeed_mps=None, remaining_wh=None, power_w=None, home_en=None,
                        reserve_wh=None, **_) -> None:
        """Read by the cost and the reserve test of each candidate loiter."""
        for k, v in (("wind_en", wind_en), ("airspeed_mps", airspeed_mps), ("remaining_wh", remaining_wh),
                     ("power_w", power_w), ("home_en", home_en), ("reserve_wh", reserve_wh)):
            if v is not None:
                self._flight[k] = v

    def _store_measurement(self, mac, t_s, rssi_dbm, east_m, north_m, up_m) -> None:
        dev = self._devices.get(mac)
        if dev is None:
            m = self.bayes.radio
            dev = self._devices[mac] = _BayesDevice(
                DevicePosterior(self.area, m, self.grid, self.bayes.margin_prior),
                ProbeRhythm(m.sensitivity_dbm, prior_s=self.bayes.rhythm_prior_s))
        up = self._up if up_m is None or not math.isfinite(up_m) else float(up_m)
        dev.posterior.add(rssi_dbm, east_m, north_m, up)
        dev.rhythm.add(t_s, rssi_dbm)
        dev.frames.append((t_s, rssi_dbm, east_m, north_m, up))

    # ------------------------------------------------------------ the posterior
    def _blocks(self, dev: _BayesDevice, t_s: float):
        tau = dev.rhythm.interval_s()
        centres, up, expo = silence_blocks(np.asarray(self._tt), np.column_stack([self._te, self._tn]),
                                           np.asarray(self._tu), dev.rhythm.scan_times_s, tau, t_s, self.block_m)
        return centres, up, expo / tau

    def view(self, mac: str, t_s: float | None = None) -> PosteriorView:
        """The device's posterior now (cached until a frame arrives or the silence term is due)."""
        dev = self._devices[mac]
        t = self._t_pos if t_s is None else t_s
        if dev.view is None or dev.view_key != dev.n_real or dev.posterior.silence_due(t):
            dev.view = dev.posterior.evaluate(lambda: self._blocks(dev, t), t)
            dev.view_key = dev.n_real
        return dev.view

    def _update_estimate(self, mac: str, t_s: float, *_) -> None:
        dev = self._devices[mac]
        v = dev.estimate_view = self.view(mac, t_s)
        region = v.region90
        if region.area_m2 <= self.bayes.region_m2 and dev.t_region_below_s is None:
            dev.t_region_below_s = t_s
        e, n = v.estimate_en
        self.estimates[mac] = Estimate(float(t_s), e, n, dev.n_real, dev.located, float("nan"), region.area_m2,
                                       region.polygon_en)
        self._t_estimate[mac] = t_s

    def decide(self, t_s: float) -> Decision | None:
        # The estimate runs from the first frame, through the scan and the transits.
        if math.isfinite(t_s) and t_s >= self._t_decide and self._done is None:
            for mac, dev in self._devices.items():
                if not dev.located and t_s - self._t_estimate.get(mac, -np.inf) >= self.bayes.estimate_every_s:
                    self._update_estimate(mac, t_s)
        return super().decide(t_s)

    # ------------------------------------------------------------ decisions
    def _check_located(self, mac: str) -> bool:
        dev = self._devices[mac]
        if dev.located or dev.n_real < self.bayes.min_frames:
            return False
        if self.estimates[mac].region_m2 > self.bayes.region_m2:
            return False
        dev.located = True
        self.estimates[mac] = replace(self.estimates[mac], converged=True)
        return True

    def _decide_now(self, t_s: float, timeout: bool) -> Decision:
        for _ in range(len(self._devices) + 1):
            active = self._active()
            if not active:
                break
            for mac in active:
                self._update_estimate(mac, t_s)
            located = [m for m in active if self._check_located(m)]
            if located:
                if self._all_located():
                    return self._finish(t_s, "converged")
                continue
            centre, radius = self._best_loiter(active, t_s, timeout)
            mac = active[0] if self.params.multi != "max" else None
            return self._circle(t_s, centre, "timeout" if timeout else "info", mac, radius)
        if self._all_located():
            return self._finish(t_s, "converged")
        return self._explore(t_s)

    def _candidates(self, active: list[str]) -> tuple[np.ndarray, np.ndarray]:
        b, a = self.bayes, self.area
        parts = [acq.uniform_candidates(self.rng, a.width_m, a.height_m, b.n_random_centres)]
        ring = np.exp(2j * np.pi * np.arange(b.ring_centres) / b.ring_centres)
        for mac in active:
            v = self._devices[mac].view
            pts, w = v.particles(self.rng, b.n_posterior_centres)
            est = self.estimates[mac]
            parts.append(pts)
            parts.append(np.asarray([est.east_m, est.north_m])[None])
            # Circles around the estimate, to hear the phone from the sides not flown yet: a
            # posterior leans on the geometry it was given, and its particles sit where it leans.
            r = 2.0 * self.params.loiter_radius_m + math.sqrt(est.region_m2 / math.pi)
            parts.append(np.column_stack([est.east_m + r * ring.real, est.north_m + r * ring.imag]))
        if self._pos is not None:
            parts.append(np.asarray(self._pos)[None])
        centres = a.clip(np.vstack(parts))
        radii = np.asarray(b.radius_factors) * self.params.loiter_radius_m
        return np.repeat(centres, len(radii), axis=0), np.tile(radii, len(centres))

    def _new_shadow_fraction(self, places: np.ndarray, dev: _BayesDevice) -> np.ndarray:
        """Share of the shadowing variance still unknown at places, from the nearest frame heard."""
        m = self.bayes.radio
        if dev.n_real == 0 or m.shadowing_sigma_db == 0:
            return np.ones(places.shape[:2])
        d, _ = cKDTree(dev.posterior.positions_en).query(places.reshape(-1, 2))
        rho2 = np.exp(-2.0 * d / m.decorrelation_m) * m.shadowing_sigma_db**2 / (m.shadowing_sigma_db**2 + m.nugget_var)
        return (1.0 - rho2).reshape(places.shape[:2])

    def _round_s(self, radii: np.ndarray) -> np.ndarray:
        """Seconds to fly once round a circle of each radius in the estimated wind."""
        wind = self._flight.get("wind_en", (0.0, 0.0))
        va = self._flight.get("airspeed_mps", 15.8)
        # Once round takes the same time wherever the circle is: one sum of chords per radius.
        rounds = {}
        for r in np.unique(radii):
            ring = circle_points(np.zeros((1, 2)), np.array([r]))[0]
            rounds[r] = sum(leg(ring[k], ring[(k + 1) % POINTS], va, wind)[0] for k in range(POINTS))
        return np.array([rounds[r] for r in radii])

    def _loiter_cost(self, centres: np.ndarray, radii: np.ndarray,
                     stay_s: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(seconds to get there and stay, feasible under the reserve) per candidate; the stay
        is once round unless given."""
        f = self._flight
        wind = f.get("wind_en", (0.0, 0.0))
        va = f.get("airspeed_mps", 15.8)
        pos = self._pos or (0.0, 0.0)
        power = f.get("power_w")
        check = power is not None and "remaining_wh" in f and "reserve_wh" in f and "home_en" in f
        stay = self._round_s(radii) if stay_s is None else stay_s
        cost, ok = np.empty(len(centres)), np.ones(len(centres), bool)
        home_wh = {}  # the way home is the same for every radius round one centre
        for i, (c, r) in enumerate(zip(centres, radii)):
            d = math.hypot(pos[0] - c[0], pos[1] - c[1])
            entry = c if d <= r else c + (np.asarray(pos) - c) * (r / d)
            t_go, flown = leg(pos, entry, va, wind)
            cost[i] = t_go + stay[i]
            if check and math.isfinite(t_go):
                key = (c[0], c[1])
                if key not in home_wh:
                    home_wh[key] = leg_energy_wh(c, f["home_en"], va, wind, power)
                go_wh = power * (flown / va) ** 3 * t_go / 3600.0  # as leg_energy_wh
                e = (go_wh + power * stay[i] / 3600.0 + self.bayes.home_factor * home_wh[key]
                     + power * self.bayes.margin_s / 3600.0)
                ok[i] = f["remaining_wh"] - e >= f["reserve_wh"]
        return cost, ok & np.isfinite(cost)

    def _outcomes(self, active: list[str], places: np.ndarray) -> list[tuple]:
        """Per open device: particles, weights, predicted power at places, the shadowing still
        unknown there, and its probe interval."""
        model, out = self.bayes.radio, []
        for mac in active:
            dev = self._devices[mac]
            pts, w = dev.view.particles(self.rng, self.bayes.n_particles)
            _, beta, _ = dev.posterior.path_loss_fit(self._cells_of(pts))
            out.append((pts, w, predicted_power(pts, beta, model, places, self._up),
                        self._new_shadow_fraction(places, dev), dev.rhythm.interval_s()))
        return out

    def _stay_s(self, outcomes: list[tuple], radii: np.ndarray) -> np.ndarray:
        """Seconds the drone would stay at each candidate: at least once round, and until a frame
        arrives or the wait times out, so a circle where nothing can be heard costs the whole
        wait (and teaches what that much silence does)."""
        rates = [heard_fraction(mu, self.bayes.radio, frac) / tau for _, _, mu, frac, tau in outcomes]
        wait = expected_wait(rates, [w for _, w, *_ in outcomes], self.params.wait_timeout_s)
        return np.maximum(self._round_s(radii), wait)

    def _acquisition(self, mac: str) -> str:
        """information or variance: staged takes the information while the device's region is
        wide (many places still possible: the variance would chase the far ones) and the
        variance once the region is one blob (the information is blind to its size then)."""
        a = self.bayes.acquisition
        if a == "staged":
            return "information" if self.estimates[mac].region_m2 > self.bayes.stage_m2 else "variance"
        return a

    def _best_loiter(self, active: list[str], t_s: float, timeout: bool) -> tuple[tuple[float, float], float]:
        centres, radii = self._candidates(active)
        places = circle_points(centres, radii)
        model = self.bayes.radio
        seen = self._outcomes(active, places)
        stay = self._stay_s(seen, radii)
        cost, ok = self._loiter_cost(centres, radii, stay)
        gain = np.zeros(len(centres))
        for mac, (pts, w, mu, frac, tau) in zip(active, seen):
            d = pairwise_distances(mu, model, stay / POINTS / tau, frac)
            kind = self._acquisition(mac)
            if kind == "information":
                gain += expected_information(d, w)
            elif kind == "distance":
                # Several devices: relative to each one's spread, as for the variance below.
                spread = max(mean_distance(w, pts), 1.0) if len(active) > 1 else 1.0
                gain += expected_distance_reduction(d, w, pts) / spread
            elif len(active) == 1:
                gain += expected_variance_reduction(d, w, pts)
            else:
                # Several devices: each one's reduction relative to its own variance, so a device
                # known to 30 m counts as much as one known to 300 m and the last to be located is
                # not starved (for one device the same choice as the absolute reduction).
                m0 = w @ pts
                gain += expected_variance_reduction(d, w, pts) / max(float(w @ (pts**2).sum(axis=1) - m0 @ m0), 1.0)
        if timeout and self._center is not None:
            # The silence here is in the posterior now; do not wait at the same circle again.
            near = np.hypot(centres[:, 0] - self._center[0], centres[:, 1] - self._center[1]) < self._radius
            ok &= ~near
        rate = np.where(ok, gain / np.maximum(cost, 1.0), -np.inf)
        if not np.isfinite(rate).any():
            # Nothing satisfies the reserve: circle where we are (the reserve rule will send it home).
            i = int(np.argmin(cost))
        else:
            i = int(np.argmax(rate))
        return (float(centres[i, 0]), float(centres[i, 1])), float(radii[i])

    def _cells_of(self, pts: np.ndarray) -> np.ndarray:
        g = self.grid
        col = np.clip(((pts[:, 0] - g.x0) / g.cell_m).astype(int), 0, g.nx - 1)
        row = np.clip(((pts[:, 1] - g.y0) / g.cell_m).astype(int), 0, g.ny - 1)
        return row * g.nx + col

    # ------------------------------------------------------------ outputs
    def posterior_maps(self, mac: str, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position posterior density (1/m^2) at grid (m, 2), and 1 where it lies in the 90 % region."""
        if mac not in self._devices:
            raise UserError(f"no measurements from device {mac!r}; known: {sorted(self._devices)}")
        return _view_maps(self.view(mac), grid)

    def estimate_maps(self, mac: str, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """posterior_maps of the posterior the current estimate was read from, None before one. It only
        reads: `view` would evaluate the posterior now, and its cache would then change what the planner
        computes later (the live page's maps must not change the mission)."""
        v = self.estimate_posterior(mac)
        return None if v is None else _view_maps(v, grid)

    def estimate_posterior(self, mac: str) -> PosteriorView | None:
        """The posterior the current estimate of `mac` (and its region) was read from."""
        return self._devices[mac].estimate_view if mac in self._devices else None

    def region_history(self, mac: str) -> float | None:
        """When the 90 % region of `mac` first fell below region_m2 (s), or None."""
        return self._devices[mac].t_region_below_s if mac in self._devices else None

    def n_pseudo(self, mac: str) -> int:
        return 0

    def replace_positions(self, position_at) -> int:
        """Re-place every frame at position_at(t_s) and rebuild the posteriors."""
        moved = 0
        for mac, dev in self._devices.items():
            frames, dev.frames = dev.frames, []
            dev.posterior = DevicePosterior(self.area, self.bayes.radio, self.grid, self.bayes.margin_prior)
            dev.rhythm = ProbeRhythm(self.bayes.radio.sensitivity_dbm, prior_s=self.bayes.rhythm_prior_s)
            dev.view = None
            for t, rssi, e, n, up in frames:
                p = position_at(t)
                if p is not None and np.all(np.isfinite(np.asarray(p, float)[:2])):
                    e, n = (float(v) for v in np.asarray(p, float)[:2])
                    moved += 1
                self._store_measurement(mac, t, rssi, e, n, up)
        return moved


def _view_maps(v: PosteriorView, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Density (1/m^2) of posterior view v at grid (m, 2) east, north m, and 1 inside its 90 % region."""
    from scipy import ndimage

    lp = ndimage.map_coordinates(v.log_post, v.grid.index_coords(grid), order=3, mode="nearest")
    w = np.exp(lp - v.log_norm)  # fine-cell weight
    return w / v.fine_cell_m**2, (w >= v.region90.cutoff).astype(float)
