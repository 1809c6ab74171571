#!/usr/bin/env python3
"""Speed of the closed loop: one 15-minute paper-single mission, and a batch.

Prints one JSON object:
- mission: a paper-single mission held for its whole 15-minute search budget
  (the stop rule is disabled with planner.k_stable=50, so it never converges
  early) and its flight home: simulated seconds, wall seconds, real-time factor
  on one core, and where the wall time goes (vehicle stepping, MAVLink
  endpoint, onboard mission, simulated sniffer), measured by timing each part
  of the same lock-step loop.
- batch (with --batch N): `cosim batch` of N seeds on --jobs processes; wall
  time, and the time 1000 runs would take at that rate (extrapolated, said so).

    python tools/bench_cosim.py            # the mission only
    python tools/bench_cosim.py --batch 100 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.cosim import AIRFRAME_STEPS_PER_TICK, WorldFrames, mission_config, time_limit_s  # noqa: E402
from cosim.onboard.mavlink.link import Link  # noqa: E402
from cosim.onboard.mission import Mission  # noqa: E402
from cosim.onboard.mavlink.transport import memory_pipe  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402
from cosim.world import World  # noqa: E402


def timed_mission(scenario) -> dict:
    """The loop of cosim.run_mission with a timer around each part (no logs, no plots)."""
    t0 = time.perf_counter()
    world = World(scenario)
    vehicle = world.vehicle
    a, b = memory_pipe(clock=lambda: vehicle.t_s)
    world.mav.attach(a)
    link = Link(b)
    frames = WorldFrames(world)
    parts = {"vehicle_s": 0.0, "mavlink_vehicle_s": 0.0, "mission_s": 0.0}
    hear = world.hear

    def timed_hear(t):
        s = time.perf_counter()
        try:
            return hear(t)
        finally:
            parts.setdefault("sniffer_s", 0.0)
            parts["sniffer_s"] += time.perf_counter() - s

    world.hear = timed_hear
    mission = Mission(link, frames, mission_config(scenario), None, np.random.default_rng(world.onboard_seed))
    setup_s = time.perf_counter() - t0
    limit = time_limit_s(scenario)
    pc = time.perf_counter
    loop0 = pc()
    while not mission.finished and vehicle.t_s < limit:
        s0 = pc()
        vehicle.step(AIRFRAME_STEPS_PER_TICK)
        world.record_position()
        s1 = pc()
        world.mav.tick()
        s2 = pc()
        mission.tick()
        s3 = pc()
        parts["vehicle_s"] += s1 - s0
        parts["mavlink_vehicle_s"] += s2 - s1
        parts["mission_s"] += s3 - s2
    loop_s = pc() - loop0
    parts["mission_s"] -= parts.get("sniffer_s", 0.0)
    sim_s = vehicle.t_s
    return {
        "scenario": scenario.name, "sim_time_s": round(sim_s, 1), "terminated": mission.terminated,
        "setup_wall_s": round(setup_s, 3), "loop_wall_s": round(loop_s, 3),
        "realtime_factor": round(sim_s / (loop_s + setup_s), 1),
        "wall_share": {k: round(v / loop_s, 3) for k, v in parts.items()},
        "part_realtime_factor": {k.replace("_s", ""): round(sim_s / v, 1) for k, v in parts.items() if v > 0},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper-single.yaml"))
    ap.add_argument("--repeat", type=int, default=3, help="missions timed (best is reported)")
    ap.add_argument("--batch", type=int, default=0, help="also time a batch of this many runs")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario, ["planner.k_stable=50"])
    runs = [timed_mission(scenario) for _ in range(args.repeat)]
    best = max(runs, key=lambda r: r["realtime_factor"])
    out = {"machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}",
           "mission": best, "mission_realtime_factors": [r["realtime_factor"] for r in runs]}
    if args.batch:
        from cosim.app.batch import run_batch

        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            b = run_batch(args.scenario, Path(tmp), args.batch, args.jobs, progress=False)
            wall = time.perf_counter() - t
        out["batch"] = {"runs": args.batch, "jobs": args.jobs, "wall_s": round(wall, 1),
                        "sim_time_s": round(b["sim_time_s"], 1),
                        "per_run_wall_s": round(wall / args.batch, 3),
                        "extrapolated_1000_runs_min": round(wall / args.batch * 1000 / 60, 1)}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
