#!/usr/bin/env python3
"""Our error-bar curves beside the paper's simulation result.

The paper (section "Real-Data Based Simulations", 1000 runs) reports the mean
localisation error +- std against time in a figure whose numbers it states in
the text: within 5 minutes the UAV is within 100 m of the device, with a mean
error below about 50 m at that time. Those two statements are drawn as points;
our curves come from `cosim batch` folders (batch.json).

    python tools/plot_paper_compare.py runs/paper-sim-batch runs/paper-single-batch --out docs/img/paper_compare.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

PAPER_POINTS = [  # (t_min, error_m, label)
    (5.0, 50.0, "paper: mean error about 50 m at 5 min"),
    (5.0, 100.0, "paper: within 100 m at 5 min"),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("batches", nargs="+", help="batch folders (each with batch.json)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    summary = {}
    for i, folder in enumerate(args.batches):
        path = Path(folder) / "batch.json"
        try:
            b = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            print(f"plot_paper_compare: error: {path}: {exc}", file=sys.stderr)
            return 2
        t = np.asarray(b["t_s"]) / 60.0
        mean, std = np.asarray(b["mean_error_m"]), np.asarray(b["std_error_m"])
        color = plt.cm.tab10(i)
        name = Path(folder).name
        ax.plot(t, mean, color=color, label=f"cosim {name}, {b['runs']} runs: mean")
        ax.fill_between(t, np.maximum(mean - std, 0), mean + std, color=color, alpha=0.15, label="+- std")
        ax.plot(t, b["median_error_m"], "--", color=color, lw=0.9, label="median")
        summary[name] = {"mean_5min_m": b["mean_error_5min_m"], "median_5min_m": b["median_error_5min_m"],
                                  "mean_15min_m": b["mean_error_15min_m"]}
    for (t, e, label), marker in zip(PAPER_POINTS, ("o", "v")):
        ax.plot(t, e, marker, color="k", ms=8, label=label)
    ax.set_xlabel("time (min)")
    ax.set_ylabel("localisation error (m)")
    ax.set_ylim(0, 400)
    ax.set_xlim(0, 15)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
