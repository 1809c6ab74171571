"""The Bayesian locator against what it claims to compute.

Each test checks behaviour or a statistic against an independent computation:
the closed-form posterior against a brute-force Gaussian marginal likelihood,
the silence approximation against Monte Carlo, the 90 % region's coverage on
data drawn from the model itself, the planner's costs against the wind
triangle, the Cramér-Rao bound against a finite-difference Fisher matrix.
All randomness comes from numpy Generators with fixed seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import ndtr
from scipy.stats import multivariate_normal

from cosim.errors import UserError
from cosim.onboard.locate import silence
from cosim.onboard.locate.area import Area
from cosim.onboard.locate.bayes import DevicePosterior, Grid
from cosim.onboard.locate.bayes_planner import BayesParams, BayesPlanner
from cosim.onboard.locate.crb import crb_rms_m
from cosim.onboard.locate.information import circle_points, heard_fraction, predicted_power
from cosim.onboard.locate.planner import Estimate, PlannerParams
from cosim.onboard.locate.radio_model import RadioModel
from cosim.onboard.locate.rhythm import ProbeRhythm

AREA = Area(1000.0, 1000.0)
UP_M = 80.0


def _pairwise(r: np.ndarray) -> np.ndarray:
    return np.hypot(r[:, None, 0] - r[None, :, 0], r[:, None, 1] - r[None, :, 1])


# --------------------------------------------------------------------------- 1. posterior vs brute force
def _frames_from_field(model: RadioModel, phone, rng: np.random.Generator, n: int = 70):
    """n frames heard at 80 m along a meandering path, RSSI = P0 - 10 n log10 d + S + F,
    with S from the exponential-covariance field at the drone positions and F white."""
    t = np.arange(n)
    r = np.column_stack([250.0 + 9.0 * t + 40.0 * np.sin(t / 3.0), 300.0 + 6.0 * t + 60.0 * np.cos(t / 5.0)])
    g = model.log_distance(r[:, 0] - phone[0], r[:, 1] - phone[1], UP_M - model.phone_height_m)
    cov_s = model.shadow_cov(_pairwise(r))
    s = rng.multivariate_normal(np.zeros(n), cov_s)
    f = rng.normal(0.0, math.sqrt(model.nugget_var), n)
    p0, expo = -22.0, 2.3
    return r, p0 - expo * g + s + f


def _brute_force(model: RadioModel, r, y, cell_xy):
    """log N(y; A b0, C + A B0 A') and the posterior mean of (P0, n) at one position."""
    n = len(y)
    g = model.log_distance(r[:, 0] - cell_xy[0], r[:, 1] - cell_xy[1], UP_M - model.phone_height_m)
    A = np.column_stack([np.ones(n), -g])
    b0 = np.array([model.p0_mean_db, model.exponent_mean])
    B0 = np.diag([model.p0_sd_db**2, model.exponent_sd**2])
    C = model.shadow_cov(_pairwise(r)) + model.nugget_var * np.eye(n)
    K = C + A @ B0 @ A.T
    ll = multivariate_normal(A @ b0, K).logpdf(y)
    beta = b0 + B0 @ A.T @ np.linalg.solve(K, y - A @ b0)  # Gaussian conditioning, not the code's form
    return ll, beta


def test_posterior_equals_the_brute_force_marginal_likelihood():
    model = RadioModel()
    rng = np.random.default_rng(20240611)
    r, y = _frames_from_field(model, (520.0, 610.0), rng)  # 70: past the posterior's first 64 rows
    grid = Grid.covering(AREA, 100.0)
    post = DevicePosterior(AREA, model, grid)
    for yi, (e, n) in zip(y, r):
        post.add(float(yi), float(e), float(n), UP_M)
    assert post.n == len(y)
    ll, beta, cov = post.path_loss_fit()
    xy = grid.centres
    # a handful of cells: near the truth, on the track, far, in the margin
    cells = [int(np.argmin(np.hypot(*(xy - p).T))) for p in ((520, 610), (300, 320), (900, 100), (50, 950), (-60, 500))]
    brute = [_brute_force(model, r, y, xy[c]) for c in cells]
    ref = cells[0]
    for c, (bll, _) in zip(cells[1:], brute[1:]):
        assert ll[c] - ll[ref] == pytest.approx(bll - brute[0][0], abs=1e-6)
    # the differences are not trivially zero: the data do discriminate between these cells
    assert max(abs(ll[c] - ll[ref]) for c in cells[1:]) > 5.0
    np.testing.assert_allclose(beta[:, ref], brute[0][1], atol=1e-6)
    far = cells[2]
    np.testing.assert_allclose(beta[:, far], brute[2][1], atol=1e-6)
    # beta covariance at one cell: (A' C^-1 A + B0^-1)^-1
    n = len(y)
    g = model.log_distance(r[:, 0] - xy[ref, 0], r[:, 1] - xy[ref, 1], UP_M - model.phone_height_m)
    A = np.column_stack([np.ones(n), -g])
    C = model.shadow_cov(_pairwise(r)) + model.nugget_var * np.eye(n)
    S = np.linalg.inv(A.T @ np.linalg.solve(C, A) + np.diag([model.p0_sd_db**-2, model.exponent_sd**-2]))
    np.testing.assert_allclose(cov[:, ref], [S[0, 0], S[0, 1], S[1, 1]], rtol=1e-6)


# --------------------------------------------------------------------------- 2. silence
def _middle_posterior(model: RadioModel, grid: Grid) -> DevicePosterior:
    """Six frames heard in the middle of the area, each as from a phone 150 m away at the prior's
    mean path loss: on their own they say little more than "a few hundred metres from here"."""
    post = DevicePosterior(AREA, model, grid)
    g = float(model.log_distance(150.0, 0.0, UP_M - model.phone_height_m))
    for e, n in ((480, 480), (520, 480), (500, 520), (480, 520), (520, 520), (500, 500)):
        post.add(float(np.round(model.p0_mean_db - model.exponent_mean * g)), e, n, UP_M)
    return post


def test_silence_moves_the_posterior_off_the_silent_ground():
    model = RadioModel()
    grid = Grid.covering(AREA, 100.0)
    # the west side, x < 450, flown on a 50 m lattice with 20 scans expected at each block, none heard
    c = np.array([(x, y) for x in np.arange(25.0, 450.0, 50.0) for y in np.arange(25.0, 1000.0, 50.0)])
    blocks = (c, np.full(len(c), UP_M), np.full(len(c), 20.0))
    calls = []

    def give():
        calls.append(1)
        return blocks

    quiet = _middle_posterior(model, grid).evaluate()
    post = _middle_posterior(model, grid)
    silent = post.evaluate(give, 100.0)
    assert calls == [1]
    again = post.evaluate(give, 101.0)  # not due yet: the cached silence term, blocks() not called
    assert calls == [1] and again.estimate_en == silent.estimate_en

    def west(v):
        return float(v.weights[v.points[:, 0] < 500.0].sum())

    assert 0.4 < west(quiet) < 0.6  # symmetric without silence
    assert west(silent) < 0.1 * west(quiet)
    assert silent.estimate_en[0] > quiet.estimate_en[0] + 15.0
    assert silent.mean_cov()[0][0] > quiet.mean_cov()[0][0] + 15.0
    # evidence added: the region shrinks
    assert silent.region90.area_m2 < quiet.region90.area_m2
    # and no silent blocks at all changes nothing
    empty = (np.empty((0, 2)), np.empty(0), np.empty(0))
    none = _middle_posterior(model, grid).evaluate(lambda: empty, 100.0)
    assert west(none) == pytest.approx(west(quiet), abs=1e-9)
    assert none.estimate_en == pytest.approx(quiet.estimate_en, abs=1e-6)


def test_evaluated_silence_agrees_with_the_exact_silence_on_every_cell():
    """evaluate() computes the silence only on the support, decimated and interpolated; against
    log_silence on every cell of the grid, the posterior it gives must stay close."""
    model = RadioModel()
    grid = Grid.covering(AREA, 100.0)
    # silence on the west side and in a south-east patch: nothing symmetric for a swapped index to hide in
    c = np.array([(x, y) for x in np.arange(25.0, 450.0, 50.0) for y in np.arange(25.0, 1000.0, 50.0)]
                 + [(x, y) for x in np.arange(625.0, 1000.0, 50.0) for y in np.arange(25.0, 300.0, 50.0)])
    blocks = (c, np.full(len(c), UP_M), np.full(len(c), 20.0))
    approx = _middle_posterior(model, grid).evaluate(lambda: blocks, 100.0)
    post = _middle_posterior(model, grid)
    ll, beta, sigma = post.path_loss_fit()
    lp = post.log_prior + ll + post.log_silence(blocks, np.arange(len(post.xy)), beta, sigma)
    exact = post._view(np.maximum(lp, lp.max() - 60.0).reshape(grid.ny, grid.nx))
    assert math.dist(approx.estimate_en, exact.estimate_en) < 10.0
    assert math.dist(approx.mean_cov()[0], exact.mean_cov()[0]) < 10.0
    assert 0.8 < approx.region90.area_m2 / exact.region90.area_m2 < 1.25
    assert exact.contains(approx.estimate_en) and approx.contains(exact.estimate_en)


def _silence_by_monte_carlo(post: DevicePosterior, blocks, cell: int, rng: np.random.Generator,
                            n: int = 200_000) -> float:
    """P(every block's scans all missed | x = the cell's centre), drawn: beta from its posterior
    given the frames, then each block's shadowing from its kriging given beta and the frames
    within three decorrelation distances (solved here, not with the code's stacked system),
    the blocks independent given beta (as the code takes them), Poisson scans thinned by
    the detection probit."""
    model, x = post.model, post.xy[cell]
    _, beta, sigma = post.path_loss_fit()
    cov = np.array([[sigma[0, cell], sigma[1, cell]], [sigma[1, cell], sigma[2, cell]]])
    b = rng.multivariate_normal(beta[:, cell], cov, n)
    r, y = post.positions_en, post.rssi_dbm
    g = model.log_distance(r[:, 0] - x[0], r[:, 1] - x[1], UP_M - model.phone_height_m)
    c_frames = model.shadow_cov(_pairwise(r)) + model.nugget_var * np.eye(len(y))
    resid = y[None, :] - (b[:, :1] - b[:, 1:] * g[None, :])  # shadowing + white at each frame
    log_miss = np.zeros(n)
    for (e, nn), up, m in zip(*blocks):
        gk = float(model.log_distance(e - x[0], nn - x[1], up - model.phone_height_m))
        h = np.hypot(r[:, 0] - e, r[:, 1] - nn)
        near = h <= 3.0 * model.decorrelation_m
        mu, var = 0.0, model.shadowing_sigma_db**2
        if near.any():
            k = model.shadow_cov(h[near])
            w = np.linalg.solve(c_frames[np.ix_(near, near)], k)
            mu, var = resid[:, near] @ w, var - k @ w
        power = b[:, 0] - b[:, 1] * gk + mu + math.sqrt(var) * rng.standard_normal(n)
        log_miss -= m * ndtr((power - model.detect_centre_dbm) / model.miss_sd_db)
    return float(np.exp(log_miss).mean())


@pytest.mark.parametrize("frames, blocks, tol", [
    # the beta prior alone (sd 8 dB in P0): the degree-3 cubature is coarsest here
    (False, ((600.0, 500.0),), 0.02),
    (True, ((600.0, 500.0),), 0.01),
    # kriged from the frames heard (the first two) and not (the rest)
    (True, ((600.0, 500.0), (400.0, 620.0), (200.0, 200.0), (900.0, 900.0)), 0.002),
])
def test_silence_integral_matches_monte_carlo_of_the_shadowing_and_path_loss(frames, blocks, tol):
    """log_silence (_node_sums: beta by cubature, the shadowing analytically, the Poisson
    thinning by its probit fit) against drawing what it integrates, at cells near, beside
    and far from the silent blocks."""
    model = RadioModel()
    grid = Grid.covering(AREA, 100.0)
    post = _middle_posterior(model, grid) if frames else DevicePosterior(AREA, model, grid)
    c = np.array(blocks)
    m = np.array([3.0, 1.0, 20.0, 8.0])[: len(c)]
    sil = (c, np.full(len(c), UP_M), m)
    cells = np.array([int(np.argmin(np.hypot(*(post.xy - p).T)))
                      for p in ((500, 800), (300, 300), (850, 500), (620, 500), (100, 900))])
    _, beta, sigma = post.path_loss_fit()
    got = np.exp(post.log_silence(sil, cells, beta, sigma))
    rng = np.random.default_rng(5)
    mc = np.array([_silence_by_monte_carlo(post, sil, int(cell), rng) for cell in cells])
    assert mc.max() > 0.004 and mc.max() - mc.min() > 0.003  # not all certain, not all alike
    np.testing.assert_allclose(got, mc, rtol=0, atol=tol)

def test_silence_lattice_interpolation_is_exact_at_its_nodes_and_bilinear_between():
    """The tail's silence comes from a lattice TAIL_STEP cells apart (uneven at its last row and
    column), bilinear between: at every lattice node it is the node's own sums, and in every
    lattice cell the bilinear blend of that cell's four corners (none extrapolated)."""
    model = RadioModel()
    grid = Grid.covering(AREA, 100.0)
    post = _middle_posterior(model, grid)
    c = np.array([(x, y) for x in np.arange(25.0, 450.0, 50.0) for y in np.arange(25.0, 1000.0, 50.0)])
    blocks = (c, np.full(len(c), UP_M), np.full(len(c), 20.0))
    kriged = post._kriging(c)
    _, beta, sigma = post.path_loss_fit()
    r0, r1, c0, c1, step = 7, 29, 4, 24, 6  # nodes 7, 13, 19, 25, 29 and 4, 10, 16, 22, 24
    rows, cols = (a.ravel() for a in np.meshgrid(np.arange(r0, r1 + 1), np.arange(c0, c1 + 1), indexing="ij"))
    got = post._node_sums_on(blocks, kriged, rows, cols, (r0, r1, c0, c1), step, beta, sigma)
    rr, cc = np.array([7, 13, 19, 25, 29]), np.array([4, 10, 16, 22, 24])
    cells = rows * grid.nx + cols
    exact = post._node_sums(blocks, kriged, cells, beta[:, cells], sigma[:, cells])
    at = {(r, q): exact[:, i] for i, (r, q) in enumerate(zip(rows, cols))}
    assert np.ptp(exact) > 1.0  # the silence varies over the box: an extrapolation would show
    for i, (r, q) in enumerate(zip(rows, cols)):
        a, b = np.searchsorted(rr, r, side="right") - 1, np.searchsorted(cc, q, side="right") - 1
        a, b = min(a, len(rr) - 2), min(b, len(cc) - 2)
        fr = (r - rr[a]) / (rr[a + 1] - rr[a])
        fc = (q - cc[b]) / (cc[b + 1] - cc[b])
        want = ((1 - fr) * (1 - fc) * at[rr[a], cc[b]] + (1 - fr) * fc * at[rr[a], cc[b + 1]]
                + fr * (1 - fc) * at[rr[a + 1], cc[b]] + fr * fc * at[rr[a + 1], cc[b + 1]])
        np.testing.assert_allclose(got[:, i], want, rtol=0, atol=1e-9, err_msg=f"row {r} column {q}")

# --------------------------------------------------------------------------- 3. the miss probability
@pytest.mark.parametrize("offset_db, var_db2, m", [
    (-15.0, 25.0, 0.3),
    (-2.0, 4.0, 0.5),
    (0.0, 25.0, 3.0),
    (3.0, 4.0, 1.0),
    (-5.0, 25.0, 20.0),
    (8.0, 25.0, 20.0),
    (20.0, 4.0, 20.0),
])
def test_miss_probability_matches_monte_carlo(offset_db, var_db2, m):
    model = RadioModel()
    centre, sd1 = model.detect_centre_dbm, model.miss_sd_db
    assert sd1 == pytest.approx(math.hypot(model.detect_sd_db, model.fading_sigma_db))
    mean = centre + offset_db
    rng = np.random.default_rng(7)
    s = mean + math.sqrt(var_db2) * rng.standard_normal(400_000)
    # fading integrated analytically: P(decode | S) = Phi((S - centre) / sd1); Poisson(m) scans
    mc = float(np.exp(-m * ndtr((s - centre) / sd1)).mean())
    got = float(np.exp(silence.log_miss_probability(mean, var_db2, m, centre, sd1)))
    assert got == pytest.approx(mc, abs=0.01)


def test_miss_probability_matches_a_scan_by_scan_simulation():
    """The same without the shortcuts: N ~ Poisson(m) scans, each with its own fading, each
    decoded by the probit of the received power; P(none heard)."""
    model = RadioModel()
    centre = model.detect_centre_dbm
    rng = np.random.default_rng(11)
    trials, cap = 200_000, 40
    for offset_db, var_db2, m in ((0.0, 25.0, 3.0), (4.0, 4.0, 0.5), (-4.0, 9.0, 8.0)):
        s = centre + offset_db + math.sqrt(var_db2) * rng.standard_normal(trials)
        n = rng.poisson(m, trials)
        assert n.max() < cap
        f = rng.normal(0.0, model.fading_sigma_db, (trials, cap))
        p = ndtr((s[:, None] + f - centre) / model.detect_sd_db)
        heard = (rng.random((trials, cap)) < p) & (np.arange(cap)[None, :] < n[:, None])
        sim = float(1.0 - heard.any(axis=1).mean())
        got = float(np.exp(silence.log_miss_probability(centre + offset_db, var_db2, m, centre,
                                                        model.miss_sd_db)))
        assert got == pytest.approx(sim, abs=0.01), (offset_db, var_db2, m)


def test_miss_probability_limits():
    model = RadioModel()
    centre, sd1 = model.detect_centre_dbm, model.miss_sd_db
    means = centre + np.linspace(-60.0, 80.0, 141)
    for m in (0.2, 1.0, 5.0, 20.0, 200.0):
        for var in (0.0, 4.0, 25.0):
            lp = silence.log_miss_probability(means, var, m, centre, sd1)
            assert np.all(np.isfinite(lp))
            assert np.all(lp >= -m - 1e-9)  # never below exp(-m)
            assert np.all(lp <= 1e-12)
            assert np.all(np.diff(lp) <= 1e-12)  # a stronger link only makes silence less likely
            assert lp[0] > -1e-6  # far below the threshold: silence is certain
            if m <= 20.0:
                # far above: only the Poisson floor is left (for m = 200 the shadowing's normal
                # tail, 16 sd down at 80 dB above with var 25, still outweighs exp(-200): not a floor)
                assert lp[-1] == pytest.approx(-m, abs=1e-3 * m)
    # broadcasting over blocks
    lp = silence.log_miss_probability(np.array([centre - 30, centre + 30]), np.array([4.0, 4.0]),
                                      np.array([3.0, 3.0]), centre, sd1)
    assert lp.shape == (2,) and lp[0] > -1e-6 and lp[1] == pytest.approx(-3.0, abs=1e-3)


# --------------------------------------------------------------------------- 4. calibration
def _lawnmower(speed_mps: float = 15.8, dt_s: float = 1.0):
    """Lanes north-south at x = 100, 300, ..., 900, flown at speed_mps, sampled every dt_s."""
    wp = []
    for i, x in enumerate(range(100, 1000, 200)):
        ys = (0.0, 1000.0) if i % 2 == 0 else (1000.0, 0.0)
        wp += [(float(x), ys[0]), (float(x), ys[1])]
    wp = np.asarray(wp)
    seg = np.hypot(*np.diff(wp, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(0.0, s[-1] / speed_mps, dt_s)
    en = np.column_stack([np.interp(t * speed_mps, s, wp[:, 0]), np.interp(t * speed_mps, s, wp[:, 1])])
    return t, en


def test_ninety_percent_region_is_calibrated_on_the_models_own_data():
    model = RadioModel(decorrelation_m=1.0)  # i.i.d. shadowing: every scan's place is independent
    grid = Grid.covering(AREA, 100.0)
    assert (grid.nx, grid.ny) == (64, 64)
    rng = np.random.default_rng(12345)
    track_t, track_en = _lawnmower()
    track_up = np.full(len(track_t), UP_M)
    interval = 6.0
    trials, hits, areas, errors, heard = 40, 0, [], [], []
    for _ in range(trials):
        phone = rng.uniform(0.0, 1000.0, 2)
        p0 = rng.normal(model.p0_mean_db, model.p0_sd_db)
        expo = rng.normal(model.exponent_mean, model.exponent_sd)
        scan_t = np.arange(rng.uniform(0, interval), track_t[-1], interval)
        scan_t = np.clip(scan_t + rng.uniform(-1.0, 1.0, len(scan_t)), 0.0, track_t[-1])
        e = np.interp(scan_t, track_t, track_en[:, 0])
        n = np.interp(scan_t, track_t, track_en[:, 1])
        g = model.log_distance(e - phone[0], n - phone[1], UP_M - model.phone_height_m)
        power = (p0 - expo * g + rng.normal(0, model.shadowing_sigma_db, len(g))
                 + rng.normal(0, model.fading_sigma_db, len(g)))
        got = rng.random(len(g)) < ndtr((power - model.detect_centre_dbm) / model.detect_sd_db)
        post = DevicePosterior(AREA, model, grid)
        for i in np.flatnonzero(got):
            post.add(float(np.round(power[i])), float(e[i]), float(n[i]), UP_M)
        centres, up, expo_s = silence.silence_blocks(track_t, track_en, track_up, scan_t[got], interval,
                                                     float(track_t[-1]), block_m=20.0)
        view = post.evaluate(lambda: (centres, up, expo_s / interval), float(track_t[-1]))
        hits += view.contains(phone)
        areas.append(view.region90.area_m2)
        errors.append(math.hypot(view.estimate_en[0] - phone[0], view.estimate_en[1] - phone[1]))
        heard.append(int(got.sum()))
    # The hit count is Binomial(40, 0.9) if the region is calibrated: mean 36, sd 1.9.
    # P(X <= 29) = 0.15 %, so a floor of 30 (75 %) fails an honest locator about once in 700
    # seeds, while one whose region holds the truth 80 % of the time fails it 1 time in 6 and
    # one at 70 % 2 times in 3: with 40 trials this catches gross over-confidence only. There
    # is no honest upper bound (P(X = 40) = 1.5 %, and the silence model is conservative by
    # design: 12 seeds of this test gave 94.6 % over 480 trials), so over-wide regions are caught
    # instead by requiring them small and the estimates close.
    assert 30 <= hits <= trials, (hits, heard)
    assert np.median(areas) < 0.1 * 1000.0 * 1000.0, np.median(areas)
    # Measured: median 69.2 m over these 40 trials; ranks 17-23 (the median's spread at n = 40)
    # are 61-74 m, so the bar sits about three of those spreads above.
    assert np.median(errors) < 90.0, np.median(errors)


# --------------------------------------------------------------------------- 5. rhythm
def _scans(rhythm: ProbeRhythm, times, rssi_dbm):
    for t in times:  # a burst of three frames per scan
        for k in range(3):
            rhythm.add(t + 0.05 * k, rssi_dbm - k)


def test_rhythm_learns_the_interval_from_strong_scans():
    rng = np.random.default_rng(3)
    r = ProbeRhythm(sensitivity_dbm=-90.0, prior_s=30.0)
    assert r.interval_s() == 30.0
    times = np.cumsum(6.0 + rng.uniform(-0.5, 0.5, 12))
    _scans(r, times, -70.0)
    assert r.n_scans == 12  # bursts are one scan each
    assert r.interval_s() == pytest.approx(6.0, abs=0.3)


def test_rhythm_errs_long_on_weak_and_missed_scans():
    r = ProbeRhythm(sensitivity_dbm=-90.0, prior_s=30.0)
    _scans(r, np.cumsum([0.0, 12.0, 6.0, 18.0]), -87.0)  # weak: below the strong level; 3 scans missed
    tau = r.interval_s()
    # Never shorter than the true 6 s, and not the 12 s a plain median of the gaps gives (that
    # would halve the silence evidence); the gap of three intervals must not count.
    assert 6.0 <= tau < 12.0


def test_rhythm_with_one_gap_keeps_the_prior():
    # One gap is k jittered intervals: a long one (scans missed in between) must not make the
    # phone look silent for minutes and the silence of the flight worthless.
    for gap in (8.0, 45.0, 678.0):
        r = ProbeRhythm(sensitivity_dbm=-90.0, prior_s=30.0)
        _scans(r, [100.0, 100.0 + gap], -60.0)
        assert r.interval_s() == 30.0


# --------------------------------------------------------------------------- 6-7. the planner's cost
def _planner(east: float, north: float) -> BayesPlanner:
    p = BayesPlanner(AREA, PlannerParams(), np.random.default_rng(0))
    p.on_position(0.0, east, north, UP_M)
    return p


def test_wind_aware_cost_prefers_the_downwind_candidate():
    p = _planner(500.0, 500.0)
    centres = np.array([[800.0, 500.0], [200.0, 500.0]])  # east, west, equally far
    radii = np.array([60.0, 60.0])
    p.on_flight_state(wind_en=(10.0, 0.0), airspeed_mps=15.8)  # blowing toward the east
    cost, ok = p._loiter_cost(centres, radii)
    assert ok.all()
    assert cost[0] < cost[1] - 10.0
    # the transit part follows the wind triangle: 240 m to the circle at 15.8 +- 10 m/s
    # (the once-round part is the same for both, so the difference is the transit's)
    assert cost[1] - cost[0] == pytest.approx(240.0 / 5.8 - 240.0 / 25.8, rel=1e-9)
    p.on_flight_state(wind_en=(0.0, 0.0))
    cost0, ok0 = p._loiter_cost(centres, radii)
    assert ok0.all()
    assert cost0[0] == pytest.approx(cost0[1], abs=1e-9)
    assert cost0[0] == pytest.approx(240.0 / 15.8 + 2 * 8 * 60.0 * math.sin(math.pi / 8) / 15.8, rel=1e-9)


def test_reserve_excludes_an_unreachable_candidate():
    p = _planner(100.0, 0.0)
    centres = np.array([[150.0, 0.0], [900.0, 0.0]])  # near home; 900 m from home
    radii = np.array([60.0, 60.0])
    state = dict(wind_en=(10.0, 0.0), airspeed_mps=15.8, power_w=30.0, home_en=(0.0, 0.0), reserve_wh=3.0)
    p.on_flight_state(remaining_wh=5.0, **state)
    cost, ok = p._loiter_cost(centres, radii)
    assert ok.tolist() == [True, False]
    # The far candidate's energy: there and round (cost), home 900 m into the 10 m/s headwind
    # at 5.8 m/s ground speed times the home factor 1.5, and 60 s of margin, all at 30 W.
    e_far = 30.0 / 3600.0 * (cost[1] + 1.5 * 900.0 / 5.8 + 60.0)
    for remaining, want in ((3.0 + e_far - 0.05, False), (3.0 + e_far + 0.05, True), (20.0, True)):
        p.on_flight_state(remaining_wh=remaining, **state)
        cost2, ok2 = p._loiter_cost(centres, radii)
        assert bool(ok2[1]) is want, remaining
        assert ok2[0]
        np.testing.assert_array_equal(cost2, cost)  # the energy state changes nothing of the time
    # without the energy state there is nothing to check: every flyable candidate is feasible
    q = _planner(100.0, 0.0)
    q.on_flight_state(wind_en=(10.0, 0.0), airspeed_mps=15.8)
    assert q._loiter_cost(centres, radii)[1].all()


def test_a_circle_where_the_phone_cannot_be_heard_costs_the_whole_wait():
    # A phone known to be at (500, 500), probing every 3 s: a loiter over it lasts one round (the
    # next frame comes in seconds); one 600 m away, where it is far below the sniffer's
    # sensitivity, keeps the drone there until the wait times out.
    model = RadioModel()
    p = _planner(500.0, 500.0)
    centres = np.array([[500.0, 500.0], [1000.0, 150.0]])
    radii = np.array([60.0, 60.0])
    places = circle_points(centres, radii)
    pts, w = np.array([[500.0, 500.0]]), np.array([1.0])
    beta = np.array([[-35.0], [2.5]])  # a weak phone
    outcomes = [(pts, w, predicted_power(pts, beta, model, places, UP_M), np.ones(places.shape[:2]), 3.0)]
    stay = p._stay_s(outcomes, radii)
    assert stay[0] == pytest.approx(p._round_s(radii)[0])
    rate = heard_fraction(outcomes[0][2], model, outcomes[0][3])[1, 0] / 3.0  # frames per second, far
    timeout = p.params.wait_timeout_s
    assert rate * timeout < 0.1
    assert stay[1] == pytest.approx((1.0 - math.exp(-rate * timeout)) / rate, rel=2e-3)
    cost, _ = p._loiter_cost(centres, radii, stay)
    cost_once, _ = p._loiter_cost(centres, radii)
    assert cost[0] == pytest.approx(cost_once[0]) and cost[1] > cost_once[1] + 60.0


def test_staged_acquisition_reads_information_while_the_region_is_wide():
    p = BayesPlanner(AREA, PlannerParams(), np.random.default_rng(0), BayesParams(acquisition="staged", stage_m2=5e4))
    for region, want in ((2e5, "information"), (4e4, "variance")):
        p.estimates["phone"] = Estimate(0.0, 500.0, 500.0, 10, False, float("nan"), region, ())
        assert p._acquisition("phone") == want
    assert BayesPlanner(AREA, PlannerParams(), np.random.default_rng(0), BayesParams(acquisition="variance"))._acquisition("phone") == "variance"


# --------------------------------------------------------------------------- 8. bad input
def test_bayes_params_reject_a_negative_region():
    with pytest.raises(UserError, match=r"planner\.bayes\.region_m2"):
        BayesParams(region_m2=-5)


def _planner_line() -> int:
    from tests.test_cosim import SMALL

    return next(i for i, line in enumerate(SMALL.splitlines(), 1) if line.startswith("planner:"))


@pytest.mark.parametrize("planner_yaml, key", [
    ("planner: {n_init: 1, method: magic}", "planner.method"),
    ("planner: {n_init: 1, method: bayes, bayes: {region_m2: -1}}", "planner.bayes.region_m2"),
])
def test_scenario_loader_names_the_bad_planner_key_and_line(tmp_path, planner_yaml, key):
    from cosim.scenario import load_scenario
    from tests.test_cosim import SMALL

    assert SMALL.count("planner: {n_init: 1}\n") == 1
    path = tmp_path / "s.yaml"
    path.write_text(SMALL.replace("planner: {n_init: 1}\n", planner_yaml + "\n"))
    with pytest.raises(UserError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert key in msg
    assert f"line {_planner_line()}" in msg, msg
    # and the same file with a good planner section loads, as the bayes method
    path.write_text(SMALL.replace("planner: {n_init: 1}\n", "planner: {n_init: 1, method: bayes}\n"))
    assert load_scenario(path).planner.method == "bayes"


# --------------------------------------------------------------------------- 9. Cramér-Rao bound
def _ring(n: int, radius: float, phase: float = 0.0, centre=(400.0, 300.0)) -> np.ndarray:
    a = phase + 2.0 * np.pi * np.arange(n) / n
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), np.full(n, UP_M)])


def _crb_by_finite_differences(phone, rx, p0, expo, sigma, dc, white, h=1e-4):
    def mu(theta):
        e, n, a, b = theta
        d2 = (rx[:, 0] - e) ** 2 + (rx[:, 1] - n) ** 2 + (rx[:, 2] - 1.5) ** 2
        return a - b * 5.0 * np.log10(d2)

    theta = np.array([phone[0], phone[1], p0, expo])
    J = np.column_stack([(mu(theta + h * np.eye(4)[k]) - mu(theta - h * np.eye(4)[k])) / (2 * h) for k in range(4)])
    C = sigma**2 * np.exp(-_pairwise(rx) / dc) + white * np.eye(len(rx))
    fim = J.T @ np.linalg.solve(C, J)
    return math.sqrt(np.trace(np.linalg.inv(fim)[:2, :2])), fim


def _two_rings(phase: float = 0.0, centre=(400.0, 300.0)) -> np.ndarray:
    """Six frames at 100 m and six at 250 m around the phone, equally spaced: symmetric, and at two
    ranges (one ring alone cannot tell P0 from n: every frame is at the same distance)."""
    return np.vstack([_ring(6, 100.0, phase, centre), _ring(6, 250.0, phase + np.pi / 6, centre)])


def test_crb_falls_with_independent_frames_and_matches_finite_differences():
    phone = (400.0, 300.0)
    args = dict(exponent=2.5, shadowing_sigma_db=5.0, white_var_db2=4.0 + 1 / 12)
    one_set = _two_rings()
    two_sets = np.vstack([one_set, _two_rings(phase=np.pi / 12)])  # twelve new, independent places
    one = crb_rms_m(phone, one_set, decorrelation_m=1.0, **args)
    two = crb_rms_m(phone, two_sets, decorrelation_m=1.0, **args)
    assert math.isfinite(one) and math.isfinite(two) and 0 < two < one
    # the rotated copy has the same Fisher information, so it doubles: the bound falls by sqrt(2)
    assert two == pytest.approx(one / math.sqrt(2.0), rel=1e-6)
    # correlated shadowing: the same frames are worth less than independent ones
    one_c = crb_rms_m(phone, one_set, decorrelation_m=200.0, **args)
    two_c = crb_rms_m(phone, two_sets, decorrelation_m=200.0, **args)
    assert one < one_c and two < two_c < one_c
    # fewer than four frames: four unknowns
    assert crb_rms_m(phone, one_set[:3], decorrelation_m=1.0, **args) == math.inf
    assert crb_rms_m(phone, np.empty((0, 3)), decorrelation_m=1.0, **args) == math.inf
    # the bound against a Fisher matrix from finite differences of the mean, off-centre geometry
    rx = np.vstack([_ring(7, 120.0, 0.3, (350.0, 260.0)), _ring(5, 260.0, 1.1, (450.0, 330.0))])
    for dc in (1.0, 50.0):
        ref, fim = _crb_by_finite_differences(phone, rx, -25.0, 2.5, 5.0, dc, 4.0 + 1 / 12)
        got = crb_rms_m(phone, rx, 2.5, 5.0, dc, 4.0 + 1 / 12)
        assert got == pytest.approx(ref, rel=1e-6)
        # one element by hand: the (P0, P0) information is 1' C^-1 1
        C = 25.0 * np.exp(-_pairwise(rx) / dc) + (4.0 + 1 / 12) * np.eye(len(rx))
        assert fim[2, 2] == pytest.approx(np.linalg.solve(C, np.ones(len(rx))).sum(), rel=1e-9)
