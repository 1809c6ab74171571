"""Expected improvement (paper Eq. EI_gauss) and candidate sets."""

import numpy as np
import pytest
from scipy.stats import norm

from cosim.onboard.locate import acquisition as acq
from cosim.onboard.locate.gp import GaussianProcess, Hyper


def test_ei_equals_monte_carlo_expectation():
    rng = np.random.default_rng(0)
    mean = np.array([-3.0, -0.5, 0.0, 0.7, 2.5])
    std = np.array([0.3, 1.0, 2.0, 0.5, 4.0])
    best = 0.4
    ei = acq.expected_improvement(mean, std, best)
    f = mean[None, :] + std[None, :] * rng.standard_normal((400_000, 5))
    mc = np.maximum(0.0, f - best)
    mc_mean, mc_se = mc.mean(0), mc.std(0) / np.sqrt(len(f))
    assert np.all(np.abs(ei - mc_mean) <= 4 * mc_se + 1e-12), (ei, mc_mean, mc_se)


def test_ei_is_zero_where_sigma_is_zero_and_never_negative():
    ei = acq.expected_improvement(np.array([5.0, -1.0, 0.0]), np.array([0.0, 0.0, 1e-300]), 0.0)
    assert ei[0] == 0.0 and ei[1] == 0.0  # the paper sets EI = 0 at sigma = 0, even when mu > mu+
    assert ei[2] == pytest.approx(1e-300 / np.sqrt(2 * np.pi), rel=1e-12)   # sigma phi(0) at mu = mu+
    # Far below mu+ the closed form's two terms nearly cancel: it must still be the small
    # positive E[max(0, f - mu+)], -3 Phi(-3) + phi(-3) = 3.83e-4 (scipy's normal, not ours).
    low = acq.expected_improvement(np.array([-3.0, -8.0]), np.array([1.0, 1.0]), 0.0)
    assert low == pytest.approx([-3 * norm.cdf(-3) + norm.pdf(-3), -8 * norm.cdf(-8) + norm.pdf(-8)], rel=1e-6)
    far = acq.expected_improvement(np.array([-1e3]), np.array([1.0]), 0.0)
    assert far[0] == 0.0


def test_ei_grows_with_mean_and_with_std():
    m = np.linspace(-2, 2, 9)
    assert np.all(np.diff(acq.expected_improvement(m, np.ones(9), 0.0)) > 0)  # exploitation
    s = np.linspace(0.1, 3, 9)
    assert np.all(np.diff(acq.expected_improvement(np.zeros(9), s, 0.5)) > 0)  # exploration


def test_ei_of_a_gp_surrogate_through_posterior_only():
    gp = GaussianProcess(Hyper(200.0, 4.47, 3.32))
    gp.add_batch(np.array([[100.0, 100.0], [900.0, 900.0]]), np.array([-60.0, -85.0]))
    pts = np.array([[100.0, 100.0], [900.0, 900.0], [500.0, 500.0]])
    best = float(gp.mean_at_data().max())
    ei = acq.ei_at(gp, pts, best)
    mean, var = gp.posterior(pts)
    assert np.allclose(ei, acq.expected_improvement(mean, np.sqrt(var), best))
    assert ei[0] > ei[1]  # near the strong measurement beats near the weak one


def test_uniform_candidates_are_seeded_and_inside():
    a = acq.uniform_candidates(np.random.default_rng(5), 1000.0, 400.0, 350)
    b = acq.uniform_candidates(np.random.default_rng(5), 1000.0, 400.0, 350)
    assert a.shape == (350, 2) and np.array_equal(a, b)
    assert a[:, 0].min() >= 0 and a[:, 0].max() <= 1000 and a[:, 1].max() <= 400
    # uniform: each quadrant holds about a quarter
    q = ((a[:, 0] > 500).astype(int) + 2 * (a[:, 1] > 200)).astype(int)
    assert np.all(np.abs(np.bincount(q, minlength=4) - 87.5) < 4 * np.sqrt(350 * 0.25 * 0.75))


def test_grid_and_local_candidates():
    g = acq.grid_candidates(1000.0, 500.0, 50.0)
    assert g.shape == (200, 2) and g.min() == pytest.approx(25.0) and g[:, 0].max() == pytest.approx(975.0)
    loc = acq.local_candidates(np.random.default_rng(1), (990.0, 500.0), 100.0, 500, 1000.0, 1000.0)
    assert loc.shape == (500, 2) and loc[:, 0].max() <= 1000.0
    assert np.all(np.hypot(loc[:, 0] - 990, loc[:, 1] - 500) <= 100.0 + 1e-9)


def test_max_aggregation_preserves_each_peak():
    m1, m2 = np.array([3.0, 0.0, -1.0]), np.array([-2.0, 0.5, 4.0])
    s1, s2 = np.array([1.0, 2.0, 0.1]), np.array([0.5, 0.5, 0.5])
    mu, sd = acq.aggregate_max([m1, m2], [s1, s2])
    assert np.array_equal(mu, [3.0, 0.5, 4.0]) and np.array_equal(sd, [1.0, 2.0, 0.5])


def test_ei_with_exploration_margin_equals_monte_carlo():
    rng = np.random.default_rng(1)
    mean, std, best, xi = np.array([0.0, 1.0]), np.array([1.0, 2.0]), 0.5, 1.5
    ei = acq.expected_improvement(mean, std, best, xi)
    f = mean + std * rng.standard_normal((400_000, 2))
    mc = np.maximum(0.0, f - best - xi)
    assert np.all(np.abs(ei - mc.mean(0)) <= 4 * mc.std(0) / np.sqrt(len(f)))
    assert np.all(ei < acq.expected_improvement(mean, std, best))  # a margin only lowers EI
