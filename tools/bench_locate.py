#!/usr/bin/env python3
"""Speed of the Bayesian locator: one decision at 300 frames, and the closed loop.

Prints one JSON object:
- decision: a BayesPlanner that has heard 300 frames (a lawnmower and loiters over
  a phone, frames drawn from its own radio model, silence on the rest) takes a new
  frame and decides the next loiter (posterior update + candidates + information
  per second), on one core. Timed for decisions where the silence term is due
  (it is re-evaluated every 30 s of flight) and where it is cached, median and max.
- closed_loop (with --seeds): paper-single missions held for the whole 15-minute
  budget (paper: k_stable 50, bayes: region_m2 1), each method's real-time factor,
  and bare JSBSim stepping measured in the same process, so the figure can be
  read as a ratio on machines of another speed.

    OPENBLAS_NUM_THREADS=1 python tools/bench_locate.py [--seeds 1,2,3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.onboard.locate.area import Area  # noqa: E402
from cosim.onboard.locate.bayes_planner import BayesPlanner  # noqa: E402
from cosim.onboard.locate.planner import PlannerParams  # noqa: E402
from cosim.onboard.locate.radio_model import RadioModel  # noqa: E402


def _flight(rng: np.random.Generator):
    """(t, e, n) at 5 Hz: a zig-zag over the area, then loiters round the phone."""
    pts = []
    for i, y in enumerate((900.0, 600.0, 300.0)):
        xs = np.arange(0.0, 1000.0, 15.8 / 5)
        pts += [(x, y) for x in (xs if i % 2 == 0 else xs[::-1])]
    for c in rng.uniform(350, 650, (200, 2)):
        a = np.arange(0.0, 2 * np.pi, 15.8 / 5 / 60.0)
        pts += list(zip(c[0] + 60 * np.cos(a), c[1] + 60 * np.sin(a)))
    p = np.asarray(pts)
    return np.arange(len(p)) / 5.0, p


def decision_bench(n_frames: int = 300, n_timed: int = 24, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    model = RadioModel()
    planner = BayesPlanner(Area(1000.0, 1000.0), PlannerParams(), np.random.default_rng(seed))
    planner.on_flight_state(wind_en=(3.0, 1.0), airspeed_mps=15.8, remaining_wh=18.0, power_w=30.0,
                            home_en=(0.0, 1000.0), reserve_wh=4.8)
    t, en = _flight(rng)
    phone = np.array([520.0, 480.0])
    scan_t = np.cumsum(rng.uniform(3.0, 9.0, 4000))
    heard = 0
    k = 0
    timed = {"silence_due": [], "silence_cached": []}
    for i in range(len(t)):
        planner.on_position(t[i], en[i, 0], en[i, 1], 80.0)
        if i == 900:
            planner.notify_scan_done(t[i])
        while k < len(scan_t) and scan_t[k] <= t[i]:
            k += 1
            g = model.log_distance(en[i, 0] - phone[0], en[i, 1] - phone[1], 80.0 - model.phone_height_m)
            p = -28.0 - 2.5 * g + rng.normal(0, 5.4)
            if p < model.sensitivity_dbm + rng.normal(0, 1.2):
                continue
            heard += 1
            s = time.perf_counter()
            planner.on_measurement(t[i], "02:00:00:00:00:01", round(p), en[i, 0], en[i, 1], 80.0)
            if heard > n_frames:
                mac = "02:00:00:00:00:01"
                due = planner._devices[mac].posterior.silence_due(t[i])
                planner._decide_now(t[i], False)
                timed["silence_due" if due else "silence_cached"].append((time.perf_counter() - s) * 1e3)
        if heard > n_frames + n_timed:
            break
    out = {"frames": n_frames}
    for key, v in timed.items():
        if v:
            out[key] = {"n": len(v), "median_ms": round(float(np.median(v)), 2), "max_ms": round(float(np.max(v)), 2)}
    return out


def _bare_jsbsim_rate(seconds: float = 60.0) -> float:
    """Simulated seconds per wall second of bare Airframe stepping (fixed trim controls)."""
    from cosim.geo import GeoOrigin
    from cosim.sim.flight.airframe import Airframe

    af = Airframe(GeoOrigin(46.518, 6.566, 400.0))
    af.reset(0.0, 0.0, 80.0, 90.0, 15.8)
    c = af.trim
    from cosim.sim.flight.controls import Controls

    ctl = Controls(c.roll, c.pitch, c.throttle_at_max_volts)
    n = int(seconds * af.RATE_HZ)
    s = time.perf_counter()
    af.step(ctl, n)
    return seconds / (time.perf_counter() - s)


def closed_loop_bench(seeds: list[int]) -> dict:
    from cosim.cosim import run_mission
    from cosim.scenario import load_scenario

    path = ROOT / "scenarios" / "paper-single.yaml"
    held = {"paper": ["planner.k_stable=50"], "bayes": ["planner.method=bayes", "planner.bayes.region_m2=1"]}
    out = {"bare_jsbsim_x": round(_bare_jsbsim_rate(), 1)}
    for method, sets in held.items():
        sim = wall = 0.0
        for seed in seeds:
            scenario = load_scenario(path, sets).with_seed(seed)
            with tempfile.TemporaryDirectory() as tmp:
                s = time.perf_counter()
                r = run_mission(scenario, Path(tmp), full_logs=False, plots=False)
                wall += time.perf_counter() - s
            sim += r["sim_time_s"]
        out[method] = {"sim_time_s": round(sim, 1), "wall_s": round(wall, 2), "realtime_factor": round(sim / wall, 1)}
    out["bare_jsbsim_x_after"] = round(_bare_jsbsim_rate(), 1)
    bare = 0.5 * (out["bare_jsbsim_x"] + out["bare_jsbsim_x_after"])
    for method in held:
        out[method]["ratio_to_bare_jsbsim"] = round(out[method]["realtime_factor"] / bare, 3)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="", help="comma-separated seeds for the closed-loop figure (none: skip it)")
    args = ap.parse_args(argv)
    out = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
           "decision": decision_bench()}
    if args.seeds:
        out["closed_loop"] = closed_loop_bench([int(s) for s in args.seeds.split(",")])
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
