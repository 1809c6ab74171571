"""Benchmark the JSBSim eBee and its wrapper; prints one JSON object.

    python tools/bench_airframe.py [--seconds 600] [--repeat 3]

Figures (all on the same model, same process):
- bare_run_steps_per_s: fdm.run() alone, trimmed cruise, no Python around it;
- wrapper_steps_per_s: Airframe.step(controls, 2) (as the vehicle calls it, the
  autopilot at 60 Hz), controls unchanged;
- wrapper_with_state_steps_per_s: the same plus one `state` read per 2 steps
  (what the closed loop costs in the airframe, without the autopilot);
- state_reads_per_s: Airframe.state alone;
- property access: fdm[name], FGPropertyNode.get_double_value and
  fdm.get_property_value, reads per second;
- reset_ms (cached trim) and trim_solve_ms (first reset at a new speed);
- every flight timing flies 30 s blocks from a fresh trimmed reset (untimed);
- *_realtime_factor = steps per second / 120 Hz;
- the model's cruise power, stall speed and maximum level speed (trim-based).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.geo import GeoOrigin  # noqa: E402
from cosim.sim.flight.airframe import Airframe  # noqa: E402
from cosim.sim.flight.controls import Controls  # noqa: E402


BLOCK_STEPS = 30 * 120  # 30 s flights from a fresh trimmed reset, so the fixed-control aircraft stays airborne


def _rate(fn, n: int, reset=None) -> float:
    """Calls per second of fn(k) over n calls in blocks; reset() (untimed) before each block."""
    elapsed = 0.0
    done = 0
    while done < n:
        k = min(BLOCK_STEPS, n - done)
        if reset is not None:
            reset()
        t0 = time.perf_counter()
        fn(k)
        elapsed += time.perf_counter() - t0
        done += k
    return n / elapsed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="simulated seconds per timing (default 600)")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved rounds, best kept (default 3)")
    args = ap.parse_args(argv)
    n_steps = int(args.seconds * Airframe.RATE_HZ)

    af = Airframe(GeoOrigin(46.52, 6.56, 400.0))
    t0 = time.perf_counter()
    af.reset(0.0, 0.0, 100.0, 0.0, 15.8)
    trim_solve_ms = 1000.0 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    for _ in range(20):
        af.reset(0.0, 0.0, 100.0, 0.0, 15.8)
    reset_ms = 1000.0 * (time.perf_counter() - t0) / 20
    tp = af.trim
    c = Controls(tp.roll, tp.pitch, tp.throttle_at_max_volts)

    def bare(n):
        run = af.fdm.run
        for _ in range(n):
            run()

    def wrapper(n):
        step = af.step
        for _ in range(n // 2):
            step(c, 2)

    def wrapper_state(n):
        step = af.step
        for _ in range(n // 2):
            step(c, 2)
            af.state

    def state(n):
        for _ in range(n):
            af.state

    def fdm_node():
        return af.fdm, af.fdm.get_property_manager().get_node("velocities/vt-fps", False)

    def getitem(n):
        fdm, _ = fdm_node()
        for _ in range(n):
            fdm["velocities/vt-fps"]

    def nodeget(n):
        g = fdm_node()[1].get_double_value
        for _ in range(n):
            g()

    def gpv(n):
        g = fdm_node()[0].get_property_value
        for _ in range(n):
            g("velocities/vt-fps")

    def again():
        af.reset(0.0, 0.0, 100.0, 0.0, 15.8)

    # Best of `repeat` interleaved rounds: the machine is shared, the best round is the least disturbed.
    timings = {
        "bare_run_steps_per_s": (bare, n_steps, again),
        "wrapper_steps_per_s": (wrapper, n_steps, again),
        "wrapper_with_state_steps_per_s": (wrapper_state, n_steps, again),
        "state_reads_per_s": (state, 50000, None),
        "prop_getitem_reads_per_s": (getitem, 200000, None),
        "prop_node_reads_per_s": (nodeget, 200000, None),
        "prop_get_property_value_reads_per_s": (gpv, 200000, None),
    }
    result = {k: 0.0 for k in timings}
    for _ in range(args.repeat):
        for k, (fn, n, rst) in timings.items():
            result[k] = max(result[k], _rate(fn, n, rst))
    result["reset_ms"] = reset_ms
    result["trim_solve_ms"] = trim_solve_ms
    for k in ("bare_run", "wrapper", "wrapper_with_state"):
        result[f"{k}_realtime_factor"] = result[f"{k}_steps_per_s"] / Airframe.RATE_HZ
    result["wrapper_fraction_of_bare"] = result["wrapper_with_state_steps_per_s"] / result["bare_run_steps_per_s"]
    # Model performance figures (level trims, 100 m above a 400 m ground, ISA).
    alt_m = 500.0
    s = af.reset(0.0, 0.0, 100.0, 0.0, 15.8)
    result["cruise_15.8_power_w"] = s.motor_current_a * s.motor_voltage_v
    result["cruise_15.8_trim_alpha_deg"] = af.trim.alpha_rad * 57.29577951308232
    result["cruise_15.8_throttle"] = af.trim.throttle_at_max_volts
    result["stall_speed_mps"] = af.stall_speed_mps(alt_m)
    result["max_level_speed_mps_12.6V"] = af.max_level_speed_mps(alt_m, 12.6)
    result["max_level_speed_mps_11.1V"] = af.max_level_speed_mps(alt_m, 11.1)
    result = {k: round(v, 4) if isinstance(v, float) else v for k, v in result.items()}
    result["simulated_s_per_timing"] = args.seconds
    result["repeat"] = args.repeat
    result["machine"] = f"{platform.machine()}, Python {platform.python_version()}"
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
