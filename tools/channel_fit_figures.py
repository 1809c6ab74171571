"""The channel fit-recovery table of docs/benchmarks.md (issue 3), which credited
`pytest tests/test_channel_fit.py` (it prints only pass or fail): the long simulated survey
of that test, fitted per seed, one JSON row each.

    PYTHONPATH=. python tools/channel_fit_figures.py [--seeds 1,2,3,4,5,6]

Survey (tests/test_channel_fit.py long_survey): 25 static devices (20 dBm, a scan of 3 frames
every 2 +- 1 s) on a 5 x 5 grid over 2 x 2 km, a lawnmower at 75 m with 20 m line spacing;
true exponent 2.2, L1m 40 dB, shadowing 5 dB / 50 m, fast fading 2 dB.
"""

from __future__ import annotations

import argparse
import json

from cosim.onboard.radio.channel_fit import fit_channel


def main(argv=None) -> int:
    from tests.test_channel_fit import TRUE, long_survey

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="1,2,3,4,5,6")
    args = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s]
    except ValueError:
        print(f"channel_fit_figures: --seeds {args.seeds!r}: expected integers separated by commas")
        return 2
    rows = []
    for seed in seeds:
        rec, _ = long_survey(seed)
        h = rec.heard
        fit = fit_channel(rec.rssi_dbm[h], rec.rx_enu[h], rec.tx_enu[h], 20.0, rec.device[h],
                          TRUE.sensitivity_dbm, TRUE.loss_curve_width_db)
        rows.append({"seed": seed, "frames_heard": int(h.sum()), "exponent": round(fit.exponent, 3),
                     "loss_1m_db": round(fit.loss_1m_db, 1), "shadowing_sigma_db": round(fit.shadowing_sigma_db, 2),
                     "decorrelation_m": round(fit.decorrelation_m, 1),
                     "fast_fading_sigma_db": round(fit.fast_fading_sigma_db, 2)})
        print(json.dumps(rows[-1]), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
