"""Algorithm 1 end to end against a small world model written here (not cosim.sim).

World: a kinematic drone at 15.8 m/s and 80 m altitude with a 35 m minimum turn
radius (waypoint and circle guidance); phones on the ground probing at intervals
uniform in [dT - eps, dT + eps] (the paper's model) in bursts of 1-2 frames; a
log-distance channel (EIRP 10 dBm, 40 dB at 1 m, exponent 2.2, 4 dB log-normal
noise per frame) and a logistic frame loss around the -90 dBm sensitivity, so
frames are rarer far away (the paper's missing-not-at-random data).
"""

from dataclasses import dataclass, field

import numpy as np
import pytest

from cosim.errors import UserError
from cosim.onboard.locate.gp import GaussianProcess
from cosim.onboard.locate.planner import Area, Decision, Planner, PlannerParams
from cosim.onboard.locate.scan import path_length_m, scan_waypoints
from cosim.onboard.locate.stop_rule import is_stable

SPEED_MPS = 15.8
ALT_M = 80.0
DT_S = 0.5


@dataclass
class Drone:
    pos: np.ndarray
    course_rad: float = 0.0  # math angle from east, counter-clockwise
    waypoints: list = field(default_factory=list)
    center: tuple | None = None
    radius_m: float = 60.0

    def step(self, dt):
        if self.center is not None:
            rel = self.pos - np.asarray(self.center)
            d, phi = np.hypot(*rel), np.arctan2(rel[1], rel[0])
            # vector-field orbit (counter-clockwise): tangent + pull towards the circle
            want = phi + np.pi / 2 + np.arctan((d - self.radius_m) / 20.0)
        elif self.waypoints:
            rel = np.asarray(self.waypoints[0]) - self.pos
            if np.hypot(*rel) < 30.0:
                self.waypoints.pop(0)
            want = np.arctan2(rel[1], rel[0])
        else:
            want = self.course_rad
        err = (want - self.course_rad + np.pi) % (2 * np.pi) - np.pi
        max_turn = SPEED_MPS / 35.0 * dt
        self.course_rad += float(np.clip(err, -max_turn, max_turn))
        self.pos = self.pos + SPEED_MPS * dt * np.array([np.cos(self.course_rad), np.sin(self.course_rad)])


@dataclass
class Phone:
    mac: str
    pos: np.ndarray
    next_t_s: float


def rssi_model(rng, d3_m, eirp_dbm=10.0):
    """Log-distance path loss + 4 dB noise -> (rssi dBm int, heard bool)."""
    rssi = eirp_dbm - 40.0 - 22.0 * np.log10(d3_m) + 4.0 * rng.standard_normal()
    p_heard = 1.0 / (1.0 + np.exp(-(rssi + 90.0) / 1.0))
    return int(round(rssi)), bool(rng.uniform() < p_heard)


def fly(planner, phones, rng, t_end_s=1800.0, start=(0.0, 1000.0), prf=(15.0, 5.0)):
    """Drive the planner until it is done. Returns (t_done, n_heard_5min)."""
    drone = Drone(np.array(start, float), course_rad=-np.pi / 4, waypoints=list(planner.scan_waypoints()))
    t, heard_5min = 0.0, 0
    while t < t_end_s:
        t_next = t + DT_S
        for ph in phones:
            while ph.next_t_s < t_next:
                tx = ph.next_t_s
                for b in range(rng.integers(1, 3)):
                    tb = tx + 0.02 * b
                    p = drone.pos + (tb - t) * SPEED_MPS * np.array([np.cos(drone.course_rad), np.sin(drone.course_rad)])
                    d3 = np.sqrt(np.sum((p - ph.pos) ** 2) + ALT_M**2)
                    rssi, ok = rssi_model(rng, d3)
                    if ok:
                        planner.on_measurement(tb, ph.mac, rssi, p[0], p[1])
                        heard_5min += tb < 300.0
                ph.next_t_s = tx + rng.uniform(prf[0] - prf[1], prf[0] + prf[1])
        drone.step(DT_S)
        t = t_next
        planner.on_position(t, drone.pos[0], drone.pos[1])
        d = planner.decide(t)
        if d is not None:
            if d.kind == "done":
                return t, heard_5min
            drone.center, drone.radius_m, drone.waypoints = d.center_en, d.radius_m, []
    return t, heard_5min


def _phones(rng, n, area=1000.0):
    return [Phone(f"02:00:00:00:00:{i:02x}", rng.uniform(0.1 * area, 0.9 * area, 2), rng.uniform(0, 15))
            for i in range(n)]


def test_scan_goes_nw_to_se_bouncing_n_init_times():
    wp = scan_waypoints(Area(1000.0, 1000.0), 2)
    assert np.allclose(wp, [(0.0, 1000.0), (1000.0, 2000.0 / 3), (0.0, 1000.0 / 3), (1000.0, 0.0)])
    # about 3 minutes at 15.8 m/s, as the paper
    assert 150.0 < path_length_m(wp) / SPEED_MPS < 220.0
    wp4 = scan_waypoints(Area(600.0, 1200.0), 4)
    assert len(wp4) == 6 and wp4[-1] == (600.0, 0.0) and [p[0] for p in wp4] == [0, 600, 0, 600, 0, 600]


def test_stop_rule_needs_k_estimates_within_delta():
    est = np.array([[0, 0], [300, 300], [500, 500], [510, 505], [495, 490], [505, 500]], float)
    assert not is_stable(est[:5], 4, 25.0)
    assert is_stable(est, 4, 25.0)
    assert not is_stable(est, 7, 25.0)


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_single_device_found_with_paper_parameters(seed):
    rng = np.random.default_rng(seed)
    phones = _phones(rng, 1)
    planner = Planner(Area(1000.0, 1000.0), PlannerParams(), np.random.default_rng(seed + 1000))
    t_done, heard = fly(planner, phones, rng)
    est = planner.estimates[phones[0].mac]
    err = np.hypot(est.east_m - phones[0].pos[0], est.north_m - phones[0].pos[1])
    print(f"seed {seed}: error {err:.1f} m at {t_done:.0f} s, {est.n_measurements} meas, {heard} in 5 min, "
          f"{planner.decisions[-1].reason}")
    assert err < 60.0   # measured 16-44 m on seeds 1-5 (sd 9.7 m over 20 seeds: 60 m is 3.8 sd above the mean)
    assert planner.decisions[-1].kind == "done"


def test_single_device_statistics_over_twenty_runs():
    """Paper: within 5 min 10-30 frames, error under 100 m, mean about 50 m (1000 runs)."""
    errs, t_done, heard = [], [], []
    for seed in range(300, 320):
        rng = np.random.default_rng(seed)
        phones = _phones(rng, 1)
        planner = Planner(Area(1000.0, 1000.0), PlannerParams(), np.random.default_rng(seed))
        t, h = fly(planner, phones, rng)
        est = planner.estimates[phones[0].mac]
        errs.append(np.hypot(est.east_m - phones[0].pos[0], est.north_m - phones[0].pos[1]))
        t_done.append(t)
        heard.append(h)
    assert 10 <= np.median(heard) <= 30  # the world is as sparse as the paper's
    # The paper's bars are a mean of about 50 m and none over 100 m; measured here: mean 23.0 m,
    # max 39.7 m, sd 9.7 m (standard error of the mean 2.2 m). Bars: the mean 3 se above, the max 60 m.
    assert np.mean(errs) < 30.0 and np.max(errs) < 60.0, np.round(errs)
    assert np.median(t_done) < 900.0


def test_online_hyperparameter_fit_runs_and_finds():
    rng = np.random.default_rng(21)
    phones = _phones(rng, 1)
    params = PlannerParams(fit_hyperparams=True, fit_min_n=15, fit_every=5)
    planner = Planner(Area(1000.0, 1000.0), params, np.random.default_rng(22))
    fly(planner, phones, rng)
    gp = planner._devices[phones[0].mac].gp
    assert gp.hyper != planner.hyper  # re-fitted at least once
    est = planner.estimates[phones[0].mac]
    assert np.hypot(est.east_m - phones[0].pos[0], est.north_m - phones[0].pos[1]) < 60.0   # measured 15.8 m


def test_same_seed_same_decisions():
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(42)
        phones = _phones(rng, 1)
        planner = Planner(Area(1000.0, 1000.0), PlannerParams(), np.random.default_rng(7))
        fly(planner, phones, rng, t_end_s=900.0)
        runs.append([(d.kind, d.t_s, d.center_en) for d in planner.decisions])
    assert runs[0] == runs[1] and len(runs[0]) > 3


@pytest.mark.parametrize("multi", ["sequential", "max"])
def test_multi_device_variants_find_three(multi):
    rng = np.random.default_rng(11)
    phones = _phones(rng, 3)
    params = PlannerParams(multi=multi, budget_s=3600.0, macs=tuple(p.mac for p in phones))
    planner = Planner(Area(1000.0, 1000.0), params, np.random.default_rng(12))
    t_done, _ = fly(planner, phones, rng, t_end_s=3600.0)
    errs = [np.hypot(planner.estimates[p.mac].east_m - p.pos[0], planner.estimates[p.mac].north_m - p.pos[1])
            for p in phones]
    print(multi, [f"{e:.0f}" for e in errs], t_done, planner.decisions[-1].reason)
    assert planner.decisions[-1].reason == "converged"
    assert all(planner.estimates[p.mac].converged for p in phones)
    assert max(errs) < 60.0   # measured 13-29 m (sequential), 15-26 m (max)


def test_bad_inputs_are_rejected_and_counted_never_crash():
    planner = Planner(Area(1000.0, 1000.0), PlannerParams(), np.random.default_rng(0))
    planner.on_position(10.0, 0.0, 1000.0)
    planner.on_position(5.0, 10.0, 1000.0)  # time backwards
    planner.on_position(11.0, float("nan"), 1000.0)
    planner.on_position(12.0, 5000.0, 1000.0)  # outside area + margin
    planner.on_measurement(10.0, "aa", -70.0, 10.0, 10.0)
    planner.on_measurement(11.0, "aa", float("nan"), 10.0, 10.0)
    planner.on_measurement(9.0, "aa", -70.0, 10.0, 10.0)  # backwards
    planner.on_measurement(12.0, "aa", -70.0, -900.0, 10.0)  # outside
    planner.on_measurement(12.0, "aa", -70.0, 10.0, float("inf"))
    planner.on_measurement(12.0, "", -70.0, 10.0, 10.0)
    planner.on_measurement(12.0, "aa", "loud", 10.0, 10.0)
    assert planner.decide(13.0) is None  # still scanning
    assert planner.decide(12.0) is None  # time backwards
    assert planner.decide(float("nan")) is None
    assert planner.rejected == {
        "position_time_backwards": 1, "position_non_finite": 1, "position_outside_area": 1,
        "rssi_non_finite": 1, "measurement_time_backwards": 1, "measurement_outside_area": 1,
        "measurement_position_non_finite": 1, "mac_invalid": 1, "measurement_not_numeric": 1,
        "decide_time_backwards": 1, "decide_time_non_finite": 1,
    }
    assert planner.n_measurements("aa") == 1
    only = Planner(Area(100.0, 100.0), PlannerParams(macs=("bb",)), np.random.default_rng(0))
    only.on_measurement(1.0, "aa", -70.0, 10.0, 10.0)
    assert only.rejected == {"mac_not_in_list": 1} and only.device_macs() == []


def test_empty_area_and_bad_params_are_user_errors():
    with pytest.raises(UserError, match="area.width_m"):
        Area(0.0, 1000.0)
    with pytest.raises(UserError, match="area.height_m"):
        Area(1000.0, float("nan"))
    with pytest.raises(UserError, match="planner.n_candidates"):
        PlannerParams(n_candidates=0)
    with pytest.raises(UserError, match="planner.multi"):
        PlannerParams(multi="all")
    with pytest.raises(UserError, match="planner.macs"):
        PlannerParams(macs="aa:bb")
    with pytest.raises(UserError, match="planner.sigma_noise"):
        PlannerParams(sigma_noise=-1.0)


def test_no_frames_at_all_explores_then_stops_on_budget():
    planner = Planner(Area(1000.0, 1000.0), PlannerParams(budget_s=900.0), np.random.default_rng(3))
    t_done, heard = fly(planner, [], np.random.default_rng(4), t_end_s=2000.0)
    kinds = [d.reason for d in planner.decisions]
    assert heard == 0 and kinds[-1] == "budget" and t_done == pytest.approx(900.0, abs=1.0)
    assert "explore" in kinds and planner.estimates == {}


def test_posterior_maps_and_decision_shape():
    planner = Planner(Area(1000.0, 1000.0), PlannerParams(), np.random.default_rng(3))
    for wp in planner.scan_waypoints():
        planner.on_position(1.0 + len(planner.rejected), *wp)
    planner.on_measurement(2.0, "aa", -60.0, 300.0, 300.0)
    planner.on_measurement(3.0, "aa", -85.0, 800.0, 800.0)
    d = planner.decide(4.0)
    assert isinstance(d, Decision) and d.kind == "circle" and d.radius_m == 60.0 and d.reason == "ei"
    assert planner.phase == "search" and planner.estimates["aa"].n_measurements == 2
    grid = np.array([[300.0, 300.0], [800.0, 800.0], [0.0, 1000.0]])
    mean, std = planner.posterior_maps("aa", grid)
    assert mean.shape == (3,) and mean[0] > mean[1] and np.all(std > 0)
    with pytest.raises(UserError, match="no measurements"):
        planner.posterior_maps("zz", grid)


def test_frames_re_placed_by_the_smoothed_track():
    """Frames placed by the filter, then re-placed by the RTS pass: closer to the truth."""
    from cosim.onboard.navfilter import NavFilter

    rng = np.random.default_rng(8)
    nf = NavFilter(pos_sigma_m=2.5, vel_sigma_mps=0.3)
    planner = Planner(Area(1000.0, 1000.0), PlannerParams(), np.random.default_rng(9))
    truth = {}
    t_fix = np.arange(0.0, 120.0, 0.2)
    for t in t_fix:  # a 60 m circle at 15.8 m/s around (500, 500)
        w = SPEED_MPS / 60.0
        p = np.array([500 + 60 * np.cos(w * t), 500 + 60 * np.sin(w * t), 80.0])
        v = np.array([-60 * w * np.sin(w * t), 60 * w * np.cos(w * t), 0.0])
        nf.add_fix(t, p + 2.5 * rng.standard_normal(3), v + 0.3 * rng.standard_normal(3))
        if rng.uniform() < 0.1:
            tf = t + 0.1
            truth[tf] = np.array([500 + 60 * np.cos(w * tf), 500 + 60 * np.sin(w * tf)])
            e, n, _ = nf.position_at(tf)
            planner.on_measurement(tf, "aa", -70.0, e, n)
    gp = planner._devices["aa"].gp
    true_x = np.array([truth[t] for t in sorted(truth)])
    before = np.sqrt(np.mean(np.sum((gp.x - true_x) ** 2, axis=1)))
    assert planner.replace_positions(nf.smoothed_position_at) == len(truth)
    after = np.sqrt(np.mean(np.sum((gp.x - true_x) ** 2, axis=1)))
    assert after < 0.8 * before, (before, after)
    ref = GaussianProcess(gp.hyper)
    ref.add_batch(gp.x, gp.y)
    pts = np.array([[500.0, 500.0], [700.0, 300.0]])
    assert np.allclose(gp.posterior(pts).mean, ref.posterior(pts).mean, rtol=1e-10)


def test_unreachable_loiter_point_does_not_stall_the_search():
    params = PlannerParams(max_transit_s=120.0, wait_timeout_s=1000.0)
    planner = Planner(Area(1000.0, 1000.0), params, np.random.default_rng(5))
    planner.notify_scan_done(0.0)
    planner.on_measurement(1.0, "aa", -70.0, 100.0, 100.0)
    d = planner.decide(2.0)
    assert d.kind == "circle"
    planner.on_position(3.0, 999.0, 999.0)  # far from the point, forever
    planner.on_measurement(50.0, "aa", -72.0, 120.0, 100.0)
    assert planner.decide(100.0) is None  # still in transit
    assert planner.decide(123.0) is None  # counted as reached (2 + 120 s), but no frame since
    planner.on_measurement(130.0, "aa", -71.0, 130.0, 100.0)
    assert planner.decide(131.0).kind == "circle"


def _silent_then_one_frame(params):
    """The drone flies east along north = 100 m for 160 s; one frame at t = 100 s at (500, 100)."""
    planner = Planner(Area(1000.0, 1000.0), params, np.random.default_rng(0))
    for t in np.arange(0.0, 160.5, 0.5):
        e = 5.0 * t
        planner.on_position(float(t), e, 100.0)
        if t == 100.0:
            planner.on_measurement(100.0, "aa", -70.0, e, 100.0)
    return planner


def test_silence_becomes_censored_readings_at_the_floor():
    planner = _silent_then_one_frame(PlannerParams(silence_dbm=-90.0, silence_s=20.0))
    # before the first frame: t = 0, 20, ..., 80 (<= 100 - 20); after it: 120, 140, 160
    assert planner.n_pseudo("aa") == 8 and planner.n_measurements("aa") == 1
    gp = planner._devices["aa"].gp
    assert np.sum(gp.y == -90.0) == 8
    assert np.allclose(sorted(gp.x[gp.y == -90.0, 0]), [0, 100, 200, 300, 400, 600, 700, 800])
    mean, _ = planner.posterior_maps("aa", np.array([[100.0, 100.0], [500.0, 100.0], [500.0, 900.0]]))
    # flown and silent looks weak; the frame's place strong; unflown ground in between
    assert mean[0] < mean[2] < mean[1]


def test_paper_mode_ignores_silence():
    planner = _silent_then_one_frame(PlannerParams(silence_dbm=None))
    assert planner.n_pseudo("aa") == 0 and planner.n_measurements("aa") == 1


def test_bad_silence_params_are_user_errors():
    with pytest.raises(UserError, match="planner.silence_dbm"):
        PlannerParams(silence_dbm=float("nan"))
    with pytest.raises(UserError, match="planner.silence_s"):
        PlannerParams(silence_s=0.0)
