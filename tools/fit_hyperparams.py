"""The paper's Figure 7: GP log likelihood and held-out MSE over an (l, sigma_f) grid.

Reads a survey CSV with columns east_m,north_m,rssi_dbm (e.g. from a simulated
exhaustive scan), or generates one (--generate) with the log-distance channel
written below. Splits it at random (seeded) into train and test halves; fits
(l, sigma, sigma_f) by maximum likelihood on the train half (gp.fit_hyperparameters);
then, holding sigma at its ML value, evaluates on a grid of (l, sigma_f):
  - the log marginal likelihood of the train half (GPML Eq. 2.30),
  - the MSE between the test half and the posterior mean of the train half,
marks the likelihood maximum (the paper's white circle) on both panels, writes a
PNG and prints JSON. Lengths are reported in metres and scaled (area side = 1).

    PYTHONPATH=. python tools/fit_hyperparams.py --generate --seed 1 --png fig7.png
    PYTHONPATH=. python tools/fit_hyperparams.py --survey survey.csv --side-m 1000 --png fig7.png
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from cosim.errors import UserError
from cosim.onboard.locate.gp import GaussianProcess, Hyper, fit_hyperparameters, log_marginal_likelihood


def generate_survey(rng: np.random.Generator, side_m: float = 1000.0, line_spacing_m: float = 50.0,
                    alt_m: float = 80.0, eirp_dbm: float = 12.0, exponent: float = 2.2, shadow_db: float = 4.0,
                    decorrelation_m: float = 40.0, fading_db: float = 2.0) -> np.ndarray:
    """An exhaustive lawn-mower scan of a phone: rows (east_m, north_m, rssi_dbm) of heard frames.

    Frames every 2-6 s along lines line_spacing_m apart at 15.8 m/s; RSSI =
    EIRP - 40 dB - 10 n log10(d) + shadowing (Gaussian field, exponential
    correlation, Gudmundson) + fast fading; logistic loss around -90 dBm.
    """
    phone = rng.uniform(0.3 * side_m, 0.7 * side_m, 2)
    t = np.cumsum(rng.uniform(2.0, 6.0, size=20000))
    path_m = t * 15.8
    line = (path_m // side_m).astype(int)
    along = path_m % side_m
    keep = line * line_spacing_m <= side_m
    line, along = line[keep], along[keep]
    east = np.where(line % 2 == 0, along, side_m - along)
    north = side_m - line * line_spacing_m
    pos = np.column_stack([east, north])
    # keep the field small enough for a dense Cholesky: only frames that can be heard
    d3 = np.sqrt(((pos - phone) ** 2).sum(1) + alt_m**2)
    mean_rssi = eirp_dbm - 40.0 - 10.0 * exponent * np.log10(d3)
    near = mean_rssi > -90.0 - 3 * shadow_db
    pos, mean_rssi = pos[near], mean_rssi[near]
    dd = np.sqrt(((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1))
    C = shadow_db**2 * np.exp(-dd / decorrelation_m) + 1e-9 * np.eye(len(pos))
    shadow = np.linalg.cholesky(C) @ rng.standard_normal(len(pos))
    rssi = np.round(mean_rssi + shadow + fading_db * rng.standard_normal(len(pos)))
    heard = rng.uniform(size=len(pos)) < 1.0 / (1.0 + np.exp(-(rssi + 90.0) / 1.0))
    return np.column_stack([pos[heard], rssi[heard]])


def read_survey(path: Path) -> np.ndarray:
    """CSV with a header including east_m,north_m,rssi_dbm -> (n,3). Bad files raise UserError."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = {"east_m", "north_m", "rssi_dbm"} - set(reader.fieldnames or [])
            if missing:
                raise UserError(f"{path}: missing column(s) {sorted(missing)}; need east_m,north_m,rssi_dbm")
            rows = []
            for i, row in enumerate(reader, start=2):
                try:
                    rows.append([float(row["east_m"]), float(row["north_m"]), float(row["rssi_dbm"])])
                except (TypeError, ValueError):
                    raise UserError(f"{path}, line {i}: not a number in {row}") from None
    except OSError as e:
        raise UserError(f"cannot read survey {path}: {e.strerror}") from None
    data = np.array(rows).reshape(-1, 3)
    data = data[np.all(np.isfinite(data), axis=1)]
    if len(data) < 10:
        raise UserError(f"{path}: only {len(data)} usable rows; need at least 10")
    return data


def grid_scores(x_tr, y_tr, x_te, y_te, sigma, ls_m, sfs):
    """LML (len(ls), len(sfs)) of the train set and MSE of the test set under each (l, sigma_f)."""
    lml = np.empty((len(ls_m), len(sfs)))
    mse = np.empty_like(lml)
    for i, l in enumerate(ls_m):
        for j, sf in enumerate(sfs):
            h = Hyper(float(l), sigma, float(sf))
            lml[i, j] = log_marginal_likelihood(x_tr, y_tr, h, grad=False)
            gp = GaussianProcess(h, prior_mean_dbm=0.0, capacity=len(y_tr))
            gp.add_batch(x_tr, y_tr)
            mse[i, j] = float(np.mean((gp.posterior(x_te).mean - y_te) ** 2))
    return lml, mse


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="GP log likelihood and held-out MSE over (l, sigma_f) (paper Fig. 7)")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--survey", type=Path, help="CSV east_m,north_m,rssi_dbm")
    src.add_argument("--generate", action="store_true", help="simulate an exhaustive scan instead")
    ap.add_argument("--side-m", type=float, default=1000.0, help="area side for the scaled length-scale")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid", type=int, default=21, help="points per axis")
    ap.add_argument("--max-train", type=int, default=400, help="subsample the train half to this many")
    ap.add_argument("--png", type=Path, default=Path("fit_hyperparams.png"))
    args = ap.parse_args(argv)
    try:
        rng = np.random.default_rng(args.seed)
        data = generate_survey(rng, args.side_m) if args.generate else read_survey(args.survey)
        perm = rng.permutation(len(data))
        half = len(data) // 2
        tr, te = data[perm[:half][: args.max_train]], data[perm[half:]]
        c = float(tr[:, 2].mean())  # centring: the train half's mean (gp.py)
        x_tr, y_tr, x_te, y_te = tr[:, :2], tr[:, 2] - c, te[:, :2], te[:, 2] - c
        ml, ml_lml = fit_hyperparameters(x_tr, y_tr, rng, n_starts=4)
        ls_m = np.geomspace(0.02, 1.0, args.grid) * args.side_m
        sfs = np.geomspace(0.5, 15.0, args.grid)
        lml, mse = grid_scores(x_tr, y_tr, x_te, y_te, ml.sigma_noise, ls_m, sfs)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    i, j = np.unravel_index(np.argmax(lml), lml.shape)
    k, m = np.unravel_index(np.argmin(mse), mse.shape)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, z, title in ((axes[0], lml, "log marginal likelihood (train)"), (axes[1], mse, "MSE (held out), dB$^2$")):
        im = ax.pcolormesh(sfs, ls_m / args.side_m, z, shading="auto")
        fig.colorbar(im, ax=ax)
        ax.plot(sfs[j], ls_m[i] / args.side_m, "o", mfc="none", mec="white", ms=12, mew=2)
        ax.set_xscale("log"), ax.set_yscale("log")
        ax.set_xlabel(r"$\sigma_f$ (dB)"), ax.set_ylabel("l (scaled, side = 1)"), ax.set_title(title)
    fig.suptitle(f"sigma = {ml.sigma_noise:.2f} dB (ML); n train {len(tr)}, test {len(te)}")
    fig.tight_layout()
    fig.savefig(args.png, dpi=110)
    out = {
        "n_train": int(len(tr)), "n_test": int(len(te)), "centre_dbm": round(c, 2),
        "ml": {"lengthscale_m": ml.lengthscale_m, "lengthscale_scaled": ml.lengthscale_m / args.side_m,
               "sigma_noise": ml.sigma_noise, "sigma_f": ml.sigma_f, "lml": ml_lml},
        "grid_max_lml": {"lengthscale_scaled": float(ls_m[i] / args.side_m), "sigma_f": float(sfs[j]),
                         "lml": float(lml[i, j]), "mse_db2": float(mse[i, j])},
        "grid_min_mse": {"lengthscale_scaled": float(ls_m[k] / args.side_m), "sigma_f": float(sfs[m]),
                         "mse_db2": float(mse[k, m])},
        "paper": {"lengthscale_scaled": 0.2, "sigma_noise": 4.47, "sigma_f": 3.32},
        "png": str(args.png),
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
