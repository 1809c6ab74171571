"""The estimator's floor: how far the argmax of the paper's GP mean is from the phone when
the data are ideal (no flight, no EI, frames wherever we like). Prints JSON, one row per
(data, GP) configuration: mean, median and p90 error over the draws.

    PYTHONPATH=. python tools/estimator_floor.py [--draws 60] [--seed0 0]

Per draw (seed s = seed0 .. seed0 + draws - 1, `np.random.default_rng(s)`): the scenario's
shadowing field (`ShadowingField(5 dB, 50 m)`), the phone uniform in [150, 850]^2 m, frames at
80 m altitude with RSSI = 12 - 40 - 25 log10(d) + S + F (F: 2 dB fast fading), those above
-90 dBm kept; the paper's GP (or a variant) on them, estimate = argmax of the posterior mean
on a 10 m grid over the km^2. The same draw serves every configuration of its data kind.

docs/benchmarks.md "The floor: what the estimator can do from ideal data" (issue 5) was made
by a script outside the repository that this tool re-makes from its description; the draws
are not the same, so its figures differ from the table's by the sampling spread (issue 17
section).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from cosim.onboard.locate.gp import GaussianProcess, Hyper, fit_hyperparameters
from cosim.sim.radio.shadowing import ShadowingField

AREA_M = 1000.0
UP_M = 80.0
EIRP_DBM, L1M_DB, EXPONENT = 12.0, 40.0, 2.5
SENSITIVITY_DBM = -90.0
GRID = np.stack(np.meshgrid(np.arange(5.0, AREA_M, 10.0), np.arange(5.0, AREA_M, 10.0)), -1).reshape(-1, 2)

CONFIGS = [  # (data, label, hyper-parameters: Hyper, or "fit" for the ML fit)
    ("uniform300", "paper (l 200 m)", Hyper.from_scaled(0.2, 4.47, 3.32, AREA_M)),
    ("near150", "l = 100 m", Hyper.from_scaled(0.1, 4.47, 3.32, AREA_M)),
    ("near150", "l = 150 m", Hyper.from_scaled(0.15, 4.47, 3.32, AREA_M)),
    ("near150", "paper, l = 200 m", Hyper.from_scaled(0.2, 4.47, 3.32, AREA_M)),
    ("near150", "l = 300 m", Hyper.from_scaled(0.3, 4.47, 3.32, AREA_M)),
    ("near150", "sigma 2, sigma_f 5", Hyper(200.0, 2.0, 5.0)),
    ("near150", "sigma 8", Hyper(200.0, 8.0, 3.32)),
    ("near150", "ML fit", "fit"),
]
DATA = {"uniform300": "300 frames uniform over 1 km^2", "near150": "150 frames within +-300 m"}


def draw(seed: int, kind: str):
    """(positions (n,2) m, rssi (n,) dBm, phone (2,) m) of one draw."""
    rng = np.random.default_rng(seed)
    field = ShadowingField(5.0, 50.0, rng)
    phone = rng.uniform(150.0, 850.0, 2)
    n = 300 if kind == "uniform300" else 150
    xy = []
    while sum(len(a) for a in xy) < n:  # keep drawing until n frames are heard
        if kind == "uniform300":
            p = rng.uniform(0.0, AREA_M, (4 * n, 2))
        else:
            p = np.clip(phone + rng.uniform(-300.0, 300.0, (4 * n, 2)), 0.0, AREA_M)
        d = np.sqrt(((p - phone) ** 2).sum(1) + UP_M**2)
        rssi = EIRP_DBM - L1M_DB - 10 * EXPONENT * np.log10(d) + field(p - phone) + 2.0 * rng.standard_normal(len(p))
        xy.append((p[rssi >= SENSITIVITY_DBM], rssi[rssi >= SENSITIVITY_DBM]))
    pos = np.concatenate([a for a, _ in xy])[:n]
    rssi = np.concatenate([b for _, b in xy])[:n]
    return pos, rssi, phone


def estimate(pos, rssi, hyper, seed: int):
    fitted = None
    if hyper == "fit":
        hyper, _ = fit_hyperparameters(pos, rssi - rssi.mean(), np.random.default_rng(10_000 + seed), n_starts=3)
        fitted = hyper
    gp = GaussianProcess(hyper)
    gp.add_batch(pos, rssi)
    mean = gp.posterior(GRID)[0]
    return GRID[int(np.argmax(mean))], fitted


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, default=60)
    ap.add_argument("--seed0", type=int, default=0)
    args = ap.parse_args(argv)
    errors = {i: [] for i in range(len(CONFIGS))}
    fits = []
    for s in range(args.seed0, args.seed0 + args.draws):
        for kind in DATA:
            pos, rssi, phone = draw(s, kind)
            for i, (k, _, hyper) in enumerate(CONFIGS):
                if k != kind:
                    continue
                est, fitted = estimate(pos, rssi, hyper, s)
                errors[i].append(float(np.hypot(*(est - phone))))
                if fitted is not None:
                    fits.append((fitted.lengthscale_m, fitted.sigma_noise, fitted.sigma_f))
    rows = []
    for i, (kind, label, _) in enumerate(CONFIGS):
        e = np.array(errors[i])
        rows.append({"data": DATA[kind], "gp": label, "mean_m": round(float(e.mean()), 1),
                     "median_m": round(float(np.median(e)), 1), "p90_m": round(float(np.percentile(e, 90)), 0)})
    f = np.array(fits)
    out = {"draws": args.draws, "seed0": args.seed0, "rows": rows,
           "ml_fit_median": {"lengthscale_m": round(float(np.median(f[:, 0])), 0),
                             "sigma_noise": round(float(np.median(f[:, 1])), 2),
                             "sigma_f": round(float(np.median(f[:, 2])), 2)} if len(f) else None}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
