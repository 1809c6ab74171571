"""The 30-minute loiter in a 12 m/s wind with moderate turbulence (issue 2's summary row,
credited to `pytest tests/test_flight.py`, which prints only pass or fail): the test's flight
per turbulence seed, its figures printed as JSON rows.

    PYTHONPATH=. python tools/turbulence_loiter.py [--seeds 11,12,13]

Per seed: the JSBSim eBee guided onto a 100 m circle round (0, 0) at the card's height,
wind 12 m/s from the north, moderate Dryden turbulence; after the first 120 s: the RMS
radius error of each 9-minute third, the largest |r - 100|, the height error RMS and maximum,
and the airspeed's spread and minimum. The test (seed 11) asserts thirds <= 10 m RMS,
|r - 100| <= 50 m, height <= 4 m RMS and <= 12 m (issue 17 section).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from cosim.sim.flight import flight_card as fc


def fly(seed: int) -> dict:
    v = fc.make_vehicle(start=(0.0, -200.0, fc.CARD_UP_M, 0.0), wind_mps=12.0, wind_from_deg=0.0,
                        turbulence="moderate", seed=seed)
    v.autopilot.guided((0.0, 0.0), 100.0, True, fc.CARD_UP_M)
    tr = fc.fly(v, 1800.0).after(120.0)
    err = np.hypot(tr.east_m, tr.north_m) - 100.0
    up = tr.up_m - fc.CARD_UP_M
    return {"seed": seed, "radius_rms_m_per_third": [round(math.sqrt(np.mean(e**2)), 2) for e in np.array_split(err, 3)],
            "radius_max_err_m": round(float(np.max(np.abs(err))), 1), "height_rms_m": round(math.sqrt(np.mean(up**2)), 2),
            "height_max_err_m": round(float(np.max(np.abs(up))), 1),
            "airspeed_sd_mps": round(float(np.std(tr.airspeed_mps)), 2),
            "airspeed_min_mps": round(float(np.min(tr.airspeed_mps)), 2)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="11,12,13")
    args = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s]
    except ValueError:
        print(f"turbulence_loiter: --seeds {args.seeds!r}: expected integers separated by commas")
        return 2
    for seed in seeds:
        print(json.dumps(fly(seed)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
