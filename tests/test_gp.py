"""The paper's GP: equal to scikit-learn, incremental == batch, LML gradient, MLE, jitter."""

import numpy as np
import pytest
from scipy.optimize import approx_fprime
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from cosim.errors import UserError
from cosim.onboard.locate.gp import (JITTER_REL, GaussianProcess, Hyper, cholesky_append, fit_hyperparameters,
                              log_marginal_likelihood, noisy_cholesky, predict, se_kernel)

PAPER = Hyper.from_scaled(0.2, 4.47, 3.32, area_side_m=1000.0)


def _rssi_data(rng, n, hyper=PAPER, side=1000.0):
    """n positions uniform in the square and a GP draw plus noise (dB)."""
    x = rng.uniform(0, side, (n, 2))
    K = se_kernel(x, x, hyper.lengthscale_m, hyper.sigma_f) + 1e-9 * np.eye(n)
    f = np.linalg.cholesky(K) @ rng.normal(size=n)
    return x, f + hyper.sigma_noise * rng.normal(size=n)


def _sklearn(hyper, noise_in_kernel):
    ls = hyper.lengthscale_m / np.sqrt(2.0)  # sklearn RBF is exp(-d^2 / (2 ls^2)); ours exp(-d^2 / l^2)
    k = ConstantKernel(hyper.sigma_f**2, "fixed") * RBF(ls, "fixed")
    jitter = JITTER_REL * hyper.sigma_f**2
    if noise_in_kernel:
        return GaussianProcessRegressor(k + WhiteKernel(hyper.sigma_noise**2 + jitter, "fixed"), alpha=0.0,
                                        optimizer=None)
    return GaussianProcessRegressor(k, alpha=hyper.sigma_noise**2 + jitter, optimizer=None)


def test_scaled_lengthscale_is_metres_times_side():
    assert PAPER.lengthscale_m == pytest.approx(200.0)
    assert PAPER.sigma_noise == 4.47 and PAPER.sigma_f == 3.32


def test_kernel_uses_l_squared_not_two_l_squared():
    k = se_kernel(np.zeros((1, 2)), np.array([[200.0, 0.0]]), 200.0, 2.0)
    assert k[0, 0] == pytest.approx(4.0 * np.exp(-1.0), rel=1e-14)


@pytest.mark.parametrize("n", [5, 60, 200])
def test_mean_and_std_equal_sklearn(n):
    rng = np.random.default_rng(11 + n)
    x, y = _rssi_data(rng, n)
    y = y - 70.0  # raw dBm-like levels
    gp = GaussianProcess(PAPER)
    gp.add_batch(x, y)
    pts = rng.uniform(0, 1000, (400, 2))
    mean, var = gp.posterior(pts)
    ref = _sklearn(PAPER, noise_in_kernel=False).fit(x, y - gp.centre_dbm)
    m_ref, s_ref = ref.predict(pts, return_std=True)
    m_ref = m_ref + gp.centre_dbm
    assert np.max(np.abs(mean - m_ref) / np.abs(m_ref)) <= 1e-8
    assert np.max(np.abs(np.sqrt(var) - s_ref) / s_ref) <= 1e-8
    # With the noise as a WhiteKernel sklearn's std is of y: ours with observation_noise=True.
    ref_w = _sklearn(PAPER, noise_in_kernel=True).fit(x, y - gp.centre_dbm)
    _, s_w = ref_w.predict(pts, return_std=True)
    _, var_y = gp.posterior(pts, observation_noise=True)
    assert np.max(np.abs(np.sqrt(var_y) - s_w) / s_w) <= 1e-8


def test_incremental_equals_batch():
    rng = np.random.default_rng(3)
    x, y = _rssi_data(rng, 150)
    gp = GaussianProcess(PAPER, capacity=8)  # forces the buffers to grow several times
    for p, r in zip(x, y):
        gp.add(p, r)
    L_batch, _ = noisy_cholesky(x, PAPER)
    assert np.allclose(gp.L, L_batch, rtol=1e-10, atol=1e-12)
    alpha = np.linalg.solve(L_batch @ L_batch.T, y - y.mean())
    pts = rng.uniform(0, 1000, (50, 2))
    m_b, v_b = predict(L_batch, alpha, x, pts, PAPER)
    m_i, v_i = gp.posterior(pts)
    assert np.allclose(m_i, m_b + y.mean(), rtol=1e-10)
    assert np.allclose(v_i, v_b, rtol=1e-10)
    # the pure append function builds the same factor
    L = np.empty((0, 0))
    for i in range(20):
        K = se_kernel(x[: i + 1], x[: i + 1], PAPER.lengthscale_m, PAPER.sigma_f)
        L, _ = cholesky_append(L, K[:i, i], K[i, i] + PAPER.sigma_noise**2 + JITTER_REL * PAPER.sigma_f**2, 0.0)
    assert np.allclose(L, L_batch[:20, :20], rtol=1e-12)


def test_mean_at_data_equals_posterior_at_data():
    rng = np.random.default_rng(5)
    x, y = _rssi_data(rng, 40)
    gp = GaussianProcess(PAPER, prior_mean_dbm=-90.0)
    gp.add_batch(x, y - 75)
    assert np.allclose(gp.mean_at_data(), gp.posterior(x).mean, rtol=1e-10)
    assert gp.centre_dbm == -90.0


def test_far_from_data_mean_reverts_to_the_centre():
    gp = GaussianProcess(PAPER)
    gp.add_batch(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([-70.0, -80.0]))
    mean, var = gp.posterior(np.array([[5000.0, 5000.0]]))
    assert mean[0] == pytest.approx(-75.0) and var[0] == pytest.approx(PAPER.sigma_f**2)


def test_lml_gradient_matches_finite_differences():
    rng = np.random.default_rng(7)
    x, y = _rssi_data(rng, 60)
    y = y - y.mean()
    h = Hyper(150.0, 3.0, 4.0)
    lml, g = log_marginal_likelihood(x, y, h)
    num = approx_fprime(h.as_log(), lambda th: log_marginal_likelihood(x, y, Hyper.from_log(th), grad=False), 1e-6)
    assert np.allclose(g, num, rtol=1e-4, atol=1e-4)
    # and the LML equals sklearn's
    ref = _sklearn(h, noise_in_kernel=False).fit(x, y)
    assert lml == pytest.approx(ref.log_marginal_likelihood_value_, rel=1e-10)
    gp = GaussianProcess(h, prior_mean_dbm=0.0)
    gp.add_batch(x, y)
    assert gp.log_marginal_likelihood() == pytest.approx(lml, rel=1e-10)


def test_mle_recovers_the_generating_hyperparameters():
    """300 points drawn with the paper's values (l = 0.2 of 1 km, sigma 4.47, sigma_f 3.32).

    l and sigma come out within 20 % on every draw. sigma_f is identified only by the
    ~(1000/200)^2 = 25 independent patches of the field, so a single draw scatters by
    ~1/sqrt(50) = 14 % (plus the bias of centring on the sample mean): we require the
    median over the draws within 20 % and every draw within 30 %.
    """
    ratios = []
    for seed in range(6):
        x, y = _rssi_data(np.random.default_rng(seed), 300)
        h, _ = fit_hyperparameters(x, y - y.mean(), np.random.default_rng(100 + seed), n_starts=3)
        ratios.append([h.lengthscale_m / PAPER.lengthscale_m, h.sigma_noise / PAPER.sigma_noise,
                       h.sigma_f / PAPER.sigma_f])
    r = np.array(ratios)
    assert np.all(np.abs(r[:, :2] - 1) <= 0.20), r
    assert np.all(np.abs(np.median(r, axis=0) - 1) <= 0.20), r
    assert np.all(np.abs(r[:, 2] - 1) <= 0.30), r


def test_repeated_positions_never_break_cholesky():
    # 200 measurements at 3 spots (loitering exactly over a point), and a tiny noise.
    rng = np.random.default_rng(9)
    spots = np.array([[100.0, 100.0], [100.0, 100.0 + 1e-9], [500.0, 500.0]])
    x = spots[rng.integers(0, 3, 200)]
    y = -70 + rng.normal(size=200)
    for h in (PAPER, Hyper(200.0, 1e-7, 3.32)):
        gp = GaussianProcess(h)
        gp.add_batch(x, y)
        pts = rng.uniform(0, 1000, (20, 2))
        mean, var = gp.posterior(pts)
        assert np.all(np.isfinite(mean))
        # The variance by hand: k** - k*^T (K + s^2 I)^-1 k*; with a 1e-7 dB noise the data are
        # (to 1e-9 m) two exact points, so the posterior is the noise-free one at those two.
        data = x if h is PAPER else spots[[0, 2]]
        noise = h.sigma_noise**2 if h is PAPER else 0.0
        kern = lambda a, b: h.sigma_f**2 * np.exp(-((a[:, None, :] - b[None, :, :]) ** 2).sum(-1) / h.lengthscale_m**2)
        ks = kern(data, pts)
        hand = h.sigma_f**2 - np.sum(ks * np.linalg.solve(kern(data, data) + noise * np.eye(len(data)), ks), axis=0)
        assert var == pytest.approx(hand, rel=1e-6, abs=1e-4 * h.sigma_f**2)
        assert np.all((mean >= y.min() - 1e-6) & (mean <= y.max() + 1e-6))
        L, jitter = noisy_cholesky(x, h)
        assert np.all(np.isfinite(L)) and jitter > 0
    # Nearly noise-free: at a repeated spot the mean is the average of what was heard there.
    at3 = np.all(x == spots[2], axis=1)
    assert gp.posterior(spots[2:3]).mean[0] == pytest.approx(y[at3].mean(), abs=1e-3)
    # A pivot that round-off pushes below the floor is clamped, not NaN.
    L, clamped = cholesky_append(np.array([[1.0]]), np.array([1.0]), 1.0 - 1e-17, 1e-10)
    assert clamped and L[1, 1] == pytest.approx(1e-5)


def test_set_hyper_refactorises():
    rng = np.random.default_rng(4)
    x, y = _rssi_data(rng, 30)
    gp = GaussianProcess(PAPER)
    gp.add_batch(x, y)
    h2 = Hyper(90.0, 2.0, 5.0)
    gp.set_hyper(h2)
    gp2 = GaussianProcess(h2)
    gp2.add_batch(x, y)
    pts = rng.uniform(0, 1000, (10, 2))
    assert np.allclose(gp.posterior(pts).mean, gp2.posterior(pts).mean, rtol=1e-10)


def test_bad_hyperparameters_raise():
    with pytest.raises(ValueError, match="sigma_noise"):
        Hyper(100.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="lengthscale_m"):
        Hyper(float("nan"), 1.0, 1.0)


def _fit_tool():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "tools" / "fit_hyperparams.py"
    spec = importlib.util.spec_from_file_location("fit_hyperparams_tool", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fit_tool_grid_maximum_agrees_with_ml_fit(tmp_path, capsys):
    import json

    tool = _fit_tool()
    data = tool.generate_survey(np.random.default_rng(1))
    csv_path = tmp_path / "survey.csv"
    np.savetxt(csv_path, data, delimiter=",", header="east_m,north_m,rssi_dbm", comments="", fmt="%.3f")
    png = tmp_path / "fig7.png"
    assert tool.main(["--survey", str(csv_path), "--grid", "9", "--png", str(png), "--seed", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert png.stat().st_size > 10_000
    ml, grid = out["ml"], out["grid_max_lml"]
    # the grid's best cell neighbours the continuous ML optimum (9 log-spaced cells per axis)
    assert abs(np.log(grid["lengthscale_scaled"] / ml["lengthscale_scaled"])) < np.log(50) / 8 * 1.01
    assert abs(np.log(grid["sigma_f"] / ml["sigma_f"])) < np.log(30) / 8 * 1.01
    assert grid["lml"] <= ml["lml"] + 1e-6
    # the likelihood's choice also predicts held-out data well (the paper's point in Fig. 7)
    assert grid["mse_db2"] <= 1.15 * out["grid_min_mse"]["mse_db2"]


def test_fit_tool_bad_survey_is_a_user_error(tmp_path, capsys):
    tool = _fit_tool()
    bad = tmp_path / "bad.csv"
    bad.write_text("east_m,north_m\n1,2\n")
    assert tool.main(["--survey", str(bad), "--png", str(tmp_path / "x.png")]) == 2
    assert "missing column" in capsys.readouterr().err
    with pytest.raises(UserError, match="cannot read survey"):
        tool.read_survey(tmp_path / "nope.csv")
