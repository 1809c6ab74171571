"""Benchmark: closed loop (Vehicle: airframe + autopilot + battery) against bare JSBSim run().

Prints one JSON object. Both are timed in the same process on the same model,
interleaved in short rounds; the best round of each is reported (as timeit
does), because on a shared machine the slow rounds measure the neighbours.

    python tools/bench_vehicle.py [--rounds 12] [--round-s 10]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

from cosim.sim.flight.airframe import Airframe
from cosim.sim.flight.flight_card import CARD_ORIGIN, CARD_UP_M, CRUISE_AIRSPEED_MPS, make_vehicle


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--round-s", type=float, default=10.0, help="simulated seconds per round")
    args = ap.parse_args(argv)
    n = int(args.round_s * Airframe.RATE_HZ)
    vehicle = make_vehicle(wind_mps=12.0, seed=1)
    vehicle.autopilot.guided((0.0, 300.0), 100.0)
    bare = Airframe(CARD_ORIGIN)
    bare.reset(0.0, 0.0, CARD_UP_M, 0.0, CRUISE_AIRSPEED_MPS)
    run = bare.fdm.run
    closed_s, bare_s, read_s = [], [], []
    reader = vehicle._nav  # the per-tick state read, timed on its own
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        vehicle.step(n)
        closed_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for _ in range(n):
            run()
        bare_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for _ in range(n // 2):
            reader.read(12.0)
        read_s.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    for _ in range(200):
        vehicle.airframe.state
    state_us = (time.perf_counter() - t0) / 200 * 1e6
    closed = args.round_s / min(closed_s)
    bare_rtf = args.round_s / min(bare_s)
    out = {
        "realtime_factor": round(closed, 1),
        "bare_fdm_realtime_factor": round(bare_rtf, 1),
        "closed_over_bare": round(closed / bare_rtf, 3),
        "realtime_factor_median": round(args.round_s / sorted(closed_s)[len(closed_s) // 2], 1),
        "bare_fdm_realtime_factor_median": round(args.round_s / sorted(bare_s)[len(bare_s) // 2], 1),
        "us_per_autopilot_tick": round(min(closed_s) / (n / 2) * 1e6, 2),
        "us_nav_read": round(min(read_s) / (n // 2) * 1e6, 2),
        "us_full_state": round(state_us, 2),
        "rounds": args.rounds, "round_s": args.round_s,
        "python": platform.python_version(), "machine": platform.machine(),
    }
    json.dump(out, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
