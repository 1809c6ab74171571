#!/usr/bin/env python3
"""Fit a log-distance channel with correlated shadowing to surveyed frames.

    python tools/fit_channel.py survey.csv [--sensitivity-dbm -90] [--loss-curve-width-db 3] [--eirp-dbm 15]

Input CSV (one row per heard frame): t_s, mac, rssi_dbm, east_m, north_m, up_m
(receiver), device_east_m, device_north_m[, device_up_m][, eirp_dbm] - what
cosim/sim/radio/survey.py writes, or a real survey with the device's surveyed
position. Frames are grouped into devices by device position.
Prints the fit as JSON (exponent, loss_1m_db, shadowing_sigma_db,
fast_fading_sigma_db, decorrelation_m, ... and the empirical variogram).
The maths is cosim/onboard/radio/channel_fit.py.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.onboard.radio.channel_fit import fit_channel, load_survey_frames  # noqa: E402
from cosim.errors import UserError  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("frames_csv")
    p.add_argument("--sensitivity-dbm", type=float, default=-90.0, help="receiver sensitivity (dBm)")
    p.add_argument("--loss-curve-width-db", type=float, default=3.0, help="10-90 %% width of the frame-loss curve (dB)")
    p.add_argument("--eirp-dbm", type=float, default=None, help="devices' EIRP when the CSV has no eirp_dbm column")
    p.add_argument("--max-lag-m", type=float, default=400.0, help="longest separation in the variogram (m)")
    p.add_argument("--no-variogram", action="store_true", help="leave the variogram arrays out of the JSON")
    args = p.parse_args(argv)
    try:
        d = load_survey_frames(args.frames_csv, args.eirp_dbm)
        fit = fit_channel(d["rssi_dbm"], d["rx_enu"], d["tx_enu"], d["eirp_dbm"], d["device"],
                          args.sensitivity_dbm, args.loss_curve_width_db, max_lag_m=args.max_lag_m)
    except UserError as exc:
        print(f"fit_channel: error: {exc}", file=sys.stderr)
        return 2
    out = fit.to_dict()
    if args.no_variogram:
        out = {k: v for k, v in out.items() if not k.startswith("variogram")}
    print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in out.items()}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
