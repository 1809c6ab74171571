"""Fly the eBee model through the standard flight card and print one JSON object.

    python tools/flight_report.py            # full card (~1 min): endurance flown
    python tools/flight_report.py --quick    # every key, fewer loiter cases, endurance extrapolated
    python tools/flight_report.py --wind 0 8 --radius 80 --json

Keys (issue 2): cruise_airspeed_mps, cruise_power_w, endurance_min and
endurance_method ("flown" | "extrapolated"), stall_speed_mps,
max_level_speed_mps, min_turn_radius_m, loiter (list of {wind_mps,
wind_from_deg, radius_m, ground_radius_mean_m, ground_radius_rms_err_m,
alt_rms_err_m, min_airspeed_mps}), realtime_factor (airframe + autopilot +
battery) and bare_fdm_realtime_factor (JSBSim run() alone, same model, same
process). The flying is in cosim/sim/flight/flight_card.py.
"""

from __future__ import annotations

import argparse
import json
import sys

from cosim.errors import UserError
from cosim.sim.flight.flight_card import run_card


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flight_report.py", description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="one compact JSON line (default: indented)")
    p.add_argument("--quick", action="store_true",
                   help="fewer cases (calm and 12 m/s from 2 directions), endurance extrapolated; under a minute")
    p.add_argument("--wind", type=float, nargs="+", metavar="MPS",
                   help="loiter wind speeds, m/s (each from 8 directions, 2 with --quick; 0 = calm once)")
    p.add_argument("--radius", type=float, metavar="M", help="loiter radius for every case, m")
    p.add_argument("--seed", type=int, default=0)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        report = run_card(quick=args.quick, winds=args.wind, radius_m=args.radius, seed=args.seed)
    except UserError as exc:
        print(f"flight_report: error: {exc}", file=sys.stderr)
        return UserError.exit_code
    json.dump(report, sys.stdout, indent=None if args.json else 2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
