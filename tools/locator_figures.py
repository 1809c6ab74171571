"""The onboard locator's correctness figures that docs/benchmarks.md credited to `pytest`
(which prints only pass or fail): the same computations as the tests, with their numbers
printed. JSON out.

    PYTHONPATH=. python tools/locator_figures.py [--only navfilter,mle,ei,planner]

- navfilter: horizontal RMS at frame times, filtered / latest raw fix / RTS-smoothed, on the
  turning track of tests/test_navfilter.py, seeds 1-6 (the test bars: issue 17 section);
- mle: ML hyper-parameters over 6 draws of 300 points made with the paper's values, as
  ratios to them (tests/test_gp.py);
- ei: closed-form EI against a 400 000-draw Monte Carlo, in standard errors (tests/test_acquisition.py);
- planner: 20 runs of the test world of tests/test_planner.py with the default planner:
  frames heard in 5 min, error and time to stop (the paper: 10-30 frames, mean ~50 m, all < 100 m).
GP mean / std against scikit-learn are printed by tools/bench_gp.py.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from cosim.onboard.locate import acquisition as acq
from cosim.onboard.locate.gp import fit_hyperparameters
from cosim.onboard.locate.planner import Area, Planner, PlannerParams


def navfilter() -> dict:
    from tests.test_navfilter import _run

    rows = []
    for seed in range(1, 7):
        filt, raw, smooth, _ = _run(seed)
        rows.append({"seed": seed, "filtered_m": round(filt, 3), "raw_m": round(raw, 3), "smoothed_m": round(smooth, 3),
                     "filtered_over_raw": round(filt / raw, 3), "smoothed_over_filtered": round(smooth / filt, 3)})
    return {"rows": rows}


def mle() -> dict:
    from tests.test_gp import PAPER, _rssi_data

    r = []
    for seed in range(6):
        x, y = _rssi_data(np.random.default_rng(seed), 300)
        h, _ = fit_hyperparameters(x, y - y.mean(), np.random.default_rng(100 + seed), n_starts=3)
        r.append([h.lengthscale_m / PAPER.lengthscale_m, h.sigma_noise / PAPER.sigma_noise, h.sigma_f / PAPER.sigma_f])
    r = np.round(np.array(r), 3)
    return {"ratio_lengthscale": r[:, 0].tolist(), "ratio_sigma_noise": r[:, 1].tolist(),
            "ratio_sigma_f": r[:, 2].tolist(), "median": np.median(r, axis=0).round(3).tolist()}


def ei() -> dict:
    rng = np.random.default_rng(0)  # as tests/test_acquisition.py
    mean = np.array([-3.0, -0.5, 0.0, 0.7, 2.5])
    std = np.array([0.3, 1.0, 2.0, 0.5, 4.0])
    best = 0.4
    closed = acq.expected_improvement(mean, std, best)
    f = mean[None, :] + std[None, :] * rng.standard_normal((400_000, 5))
    mc = np.maximum(0.0, f - best)
    se = mc.std(0) / np.sqrt(len(f))
    return {"ei": closed.round(6).tolist(), "monte_carlo": mc.mean(0).round(6).tolist(),
            # (a point 11 sigma below mu+: no draw improves on it, so no standard error: its difference)
            "diff_in_standard_errors": np.where(se > 0, np.abs(closed - mc.mean(0)) / np.where(se > 0, se, 1.0),
                                                np.abs(closed - mc.mean(0))).round(2).tolist()}


def planner() -> dict:
    from tests.test_planner import _phones, fly

    errs, t_done, heard = [], [], []
    for seed in range(300, 320):  # as test_single_device_statistics_over_twenty_runs
        rng = np.random.default_rng(seed)
        phones = _phones(rng, 1)
        p = Planner(Area(1000.0, 1000.0), PlannerParams(), np.random.default_rng(seed))
        t, h = fly(p, phones, rng)
        est = p.estimates[phones[0].mac]
        errs.append(float(np.hypot(est.east_m - phones[0].pos[0], est.north_m - phones[0].pos[1])))
        t_done.append(t)
        heard.append(h)
    e = np.array(errs)
    return {"seeds": [300, 320], "median_heard_5min": float(np.median(heard)), "mean_error_m": round(float(e.mean()), 1),
            "sd_error_m": round(float(e.std()), 1), "max_error_m": round(float(e.max()), 1),
            "median_time_to_stop_s": round(float(np.median(t_done)), 0), "errors_m": np.round(e, 1).tolist()}


FIGURES = {"navfilter": navfilter, "mle": mle, "ei": ei, "planner": planner}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default=",".join(FIGURES), help="comma-separated: " + ", ".join(FIGURES))
    args = ap.parse_args(argv)
    names = [n for n in args.only.split(",") if n]
    bad = [n for n in names if n not in FIGURES]
    if bad:
        print(f"locator_figures: unknown figure(s) {', '.join(bad)}; known: {', '.join(FIGURES)}")
        return 2
    print(json.dumps({n: FIGURES[n]() for n in names}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
