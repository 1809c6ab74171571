"""Benchmark the onboard GP + EI decision against scikit-learn; prints JSON.

For n = 50, 150, 300 measurements and n* = 350 and 10,000 candidates:
- update_ms: appending the n-th measurement (incremental Cholesky, O(n^2));
- decision_ms: sample candidates, posterior mean/var (Eqs. GPmean, GPvariance),
  mu+ over the data, EI (Eq. EI_gauss), argmax of EI and of the mean;
- update_plus_decision_ms: both, as the planner does them per new frame;
- sklearn_fit_predict_ms: GaussianProcessRegressor with the same fixed kernel
  (ConstantKernel * RBF(l / sqrt 2), noise as alpha, optimizer=None) fit + predict;
- max_abs_diff_mean_dbm / max_abs_diff_std_db against scikit-learn;
- speedup = sklearn_fit_predict_ms / update_plus_decision_ms;
- planner: Planner.on_measurement + decide() per frame (350 + 64 local candidates).
Medians over `--reps` repetitions. Wall-clock timing is fine here: this is a
benchmark, not logic. scikit-learn is a bench/test dependency only.

    PYTHONPATH=. python tools/bench_gp.py [--reps 30] [--seed 0] [--threads 1]

--threads limits the BLAS thread pool (threadpoolctl) for both us and scikit-learn:
1 by default, like the paper's single-core ARM, and because a shared 2-core machine
makes multi-threaded BLAS on these small matrices erratic; 0 = the library default.
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import time

import numpy as np

from cosim.onboard.locate import acquisition as acq
from cosim.onboard.locate.gp import JITTER_REL, GaussianProcess, Hyper

AREA_M = 1000.0
HYPER = Hyper.from_scaled(0.2, 4.47, 3.32, AREA_M)  # the paper's values


def _data(rng: np.random.Generator, n: int):
    """n positions uniform in the square, RSSI = log-distance + GP-like noise (dBm)."""
    x = rng.uniform(0, AREA_M, (n, 2))
    d3 = np.sqrt(((x - 420.0) ** 2).sum(1) + 80.0**2)
    return x, -30.0 - 22.0 * np.log10(d3) + 4.47 * rng.standard_normal(n)


def _decision(gp: GaussianProcess, rng: np.random.Generator, n_cand: int):
    cands = acq.uniform_candidates(rng, AREA_M, AREA_M, n_cand)
    mean, var = gp.posterior(cands)
    best = float(gp.mean_at_data().max())  # mu+ over the observed locations
    ei = acq.expected_improvement(mean, np.sqrt(var), best)
    return cands[int(np.argmax(ei))], cands[int(np.argmax(mean))]


def _median_ms(fn, reps: int) -> float:
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e3)


def bench(n: int, n_cand: int, reps: int, seed: int) -> dict:
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    rng = np.random.default_rng(seed)
    x, y = _data(rng, n)
    base = GaussianProcess(HYPER, capacity=512)
    base.add_batch(x[:-1], y[:-1])

    # update alone, and update + decision, each on a fresh copy holding n-1 points
    ups, fulls = [], []
    for _ in range(reps):
        g = copy.deepcopy(base)
        t0 = time.perf_counter()
        g.add(x[-1], y[-1])
        t1 = time.perf_counter()
        _decision(g, rng, n_cand)
        t2 = time.perf_counter()
        ups.append(t1 - t0)
        fulls.append(t2 - t0)
    gp = copy.deepcopy(base)
    gp.add(x[-1], y[-1])
    dec_ms = _median_ms(lambda: _decision(gp, rng, n_cand), reps)

    # scikit-learn on the same (centred) data, the same fixed kernel
    c = gp.centre_dbm
    kernel = ConstantKernel(HYPER.sigma_f**2, "fixed") * RBF(HYPER.lengthscale_m / np.sqrt(2.0), "fixed")
    alpha = HYPER.sigma_noise**2 + JITTER_REL * HYPER.sigma_f**2
    cands = acq.uniform_candidates(rng, AREA_M, AREA_M, n_cand)

    def sk():
        m = GaussianProcessRegressor(kernel, alpha=alpha, optimizer=None).fit(x, y - c)
        return m.predict(cands, return_std=True)

    sk_ms = _median_ms(sk, max(5, reps // 3))
    m_sk, s_sk = sk()
    mean, var = gp.posterior(cands)
    full_ms = float(np.median(fulls) * 1e3)
    return {
        "n": n, "n_candidates": n_cand,
        "update_ms": round(float(np.median(ups) * 1e3), 4),
        "decision_ms": round(dec_ms, 3),
        "update_plus_decision_ms": round(full_ms, 3),
        "sklearn_fit_predict_ms": round(sk_ms, 3),
        "speedup_vs_sklearn": round(sk_ms / full_ms, 2),
        "max_abs_diff_mean_dbm": float(np.max(np.abs(mean - (m_sk + c)))),
        "max_abs_diff_std_db": float(np.max(np.abs(np.sqrt(var) - s_sk))),
    }


def bench_planner(n: int, reps: int, seed: int) -> dict:
    """Planner.on_measurement + decide() with n measurements heard (public API only): the
    whole per-frame cost on board, with 350 + 64 local candidates, estimate and stop rule."""
    from cosim.onboard.locate.planner import Area, Planner, PlannerParams

    rng = np.random.default_rng(seed)
    x, y = _data(rng, n + reps)
    pl = Planner(Area(AREA_M, AREA_M), PlannerParams(k_stable=10**6, budget_s=1e9), np.random.default_rng(seed))
    t = 0.0
    for wp in pl.scan_waypoints():
        t += 1.0
        pl.on_position(t, *wp)
    for i in range(n - 1):
        t += 1.0
        pl.on_measurement(t, "aa", y[i], *x[i])
    ts = []
    for i in range(n - 1, n - 1 + reps):
        t += 1.0
        if pl.decisions:
            pl.on_position(t, *pl.decisions[-1].center_en)  # at the loiter point: the next frame decides
        t0 = time.perf_counter()
        pl.on_measurement(t + 0.5, "aa", y[i], *x[i])
        d = pl.decide(t + 0.5)
        ts.append(time.perf_counter() - t0)
        assert d is not None and d.kind == "circle"
    return {"n": n, "planner_measurement_plus_decide_ms": round(float(np.median(ts) * 1e3), 3)}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(args.threads if args.threads > 0 else None):
        bench(50, 350, 3, args.seed)  # warm-up: imports, BLAS initialisation
        rows = [bench(n, m, args.reps, args.seed) for n in (50, 150, 300) for m in (350, 10_000)]
        planner_rows = [bench_planner(n, args.reps, args.seed) for n in (50, 150, 300)]
    goal = next(r for r in rows if r["n"] == 300 and r["n_candidates"] == 350)
    out = {
        "machine": {"python": platform.python_version(), "machine": platform.machine(), "processor": platform.processor()},
        "kernel": "sigma_f^2 exp(-d^2/l^2), l=200 m, sigma=4.47, sigma_f=3.32",
        "blas_threads": args.threads if args.threads > 0 else "default",
        "reps": args.reps,
        "results": rows,
        "planner": planner_rows,
        "goal_n300_nstar350": {
            "update_plus_decision_ms": goal["update_plus_decision_ms"], "target_ms": 2.0,
            "speedup_vs_sklearn": goal["speedup_vs_sklearn"], "target_speedup": 3.0,
            "met": goal["update_plus_decision_ms"] <= 2.0 and goal["speedup_vs_sklearn"] >= 3.0,
        },
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
