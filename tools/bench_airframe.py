"""Benchmark the JSBSim eBee and its wrapper; prints one JSON object.

    python tools/bench_airframe.py [--seconds 600]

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
- *_realtime_factor = steps per second / 120 Hz.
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
from cosim.sim.airframe import Airframe, Controls  # noqa: E402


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

    result = {}
    result["bare_run_steps_per_s"] = _rate(bare, n_steps, again)
    result["wrapper_steps_per_s"] = _rate(wrapper, n_steps, again)
    result["wrapper_with_state_steps_per_s"] = _rate(wrapper_state, n_steps, again)
    result["state_reads_per_s"] = _rate(state, 50000)
    result["prop_getitem_reads_per_s"] = _rate(getitem, 200000)
    result["prop_node_reads_per_s"] = _rate(nodeget, 200000)
    result["prop_get_property_value_reads_per_s"] = _rate(gpv, 200000)
    result["reset_ms"] = reset_ms
    result["trim_solve_ms"] = trim_solve_ms
    for k in ("bare_run", "wrapper", "wrapper_with_state"):
        result[f"{k}_realtime_factor"] = result[f"{k}_steps_per_s"] / Airframe.RATE_HZ
    result["wrapper_fraction_of_bare"] = result["wrapper_with_state_steps_per_s"] / result["bare_run_steps_per_s"]
    result = {k: round(v, 4) if isinstance(v, float) else v for k, v in result.items()}
    result["simulated_s_per_timing"] = args.seconds
    result["machine"] = f"{platform.machine()}, Python {platform.python_version()}"
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
