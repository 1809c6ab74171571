#!/usr/bin/env python3
"""Speed of the closed loop: one 15-minute paper-single mission, and a batch.

Prints one JSON object:
- mission: a paper-single mission held for its whole 15-minute search budget
  (the stop rule is disabled with planner.k_stable=50, so it never converges
  early) and its flight home: simulated seconds, wall seconds, real-time factor
  on one core, and where the wall time goes (vehicle stepping, MAVLink
  endpoint, onboard mission, simulated sniffer), measured by timing each part
  of the same lock-step loop.
- bare_jsbsim_x: bare JSBSim stepping of the same model (trimmed cruise, fixed
  controls), timed right before and right after each mission, and the mission's
  ratio to it: a shared machine moves both by tens of per cent, the ratio holds.
- batch (with --batch N): `cosim batch` of N seeds on --jobs processes; wall
  time, CPU time per run, and the time 1000 runs would take at that rate
  (extrapolated, said so); --scheduler local / tcp://... times it on Dask.
- engines (with --engines N): the same N-run batch on the embedded pool and on
  a local Dask cluster of --jobs workers, wall time of each (startup included).
- profile (with --profile): cProfile of one mission, the top functions by own time.

    python tools/bench_cosim.py            # the mission only
    python tools/bench_cosim.py --batch 100 --jobs 2
    python tools/bench_cosim.py --repeat 0 --engines 8
    python tools/bench_cosim.py --repeat 0 --profile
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

from cosim.cosim import (AIRFRAME_STEPS_PER_TICK, WorldFrames, mission_config, one_blas_thread,  # noqa: E402
                         time_limit_s)
from cosim.onboard.mavlink.link import Link  # noqa: E402
from cosim.onboard.mission import Mission  # noqa: E402
from cosim.onboard.mavlink.transport import memory_pipe  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402
from cosim.world import World  # noqa: E402


def timed_mission(scenario) -> dict:
    """The loop of cosim.run_mission (one BLAS thread, as there) with a timer around each part
    (no logs, no plots)."""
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
    with one_blas_thread():  # as run_mission flies it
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


def bare_jsbsim_x(seconds: float = 60.0) -> float:
    """Simulated seconds per wall second of bare JSBSim stepping on the same model."""
    from cosim.geo import GeoOrigin
    from cosim.sim.flight.airframe import Airframe
    from cosim.sim.flight.controls import Controls

    af = Airframe(GeoOrigin(46.518, 6.566, 400.0))
    af.reset(0.0, 0.0, 80.0, 90.0, 15.8)
    t = af.trim
    ctl = Controls(t.roll, t.pitch, t.throttle_at_max_volts)
    run = af.fdm.run
    af.step(ctl, 1)
    n = int(seconds * af.RATE_HZ)
    s = time.perf_counter()
    for _ in range(n):
        run()
    return seconds / (time.perf_counter() - s)


def profile_mission(scenario, top: int = 25) -> list[dict]:
    """cProfile of one mission loop: the `top` functions by their own time."""
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    timed_mission(scenario)
    prof.disable()
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values())
    rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:top]
    return [{"function": f"{Path(f).name}:{line}({name})", "calls": v[1], "own_share": round(v[2] / total, 3),
             "cumulative_s": round(v[3], 3)} for (f, line, name), v in rows]


def cpu_time_s() -> float:
    """CPU seconds of this process and its finished children (a batch's workers)."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def timed_batch(scenario_path: str, runs: int, jobs: int, scheduler: str | None, overrides=()) -> dict:
    from cosim.app.batch import run_batch

    with tempfile.TemporaryDirectory() as tmp:
        t, c = time.perf_counter(), cpu_time_s()
        b = run_batch(scenario_path, Path(tmp), runs, jobs, tuple(overrides), progress=False, scheduler=scheduler)
        wall, cpu = time.perf_counter() - t, cpu_time_s() - c
    out = {"runs": runs, "jobs": jobs, "engine": scheduler or "pool", "wall_s": round(wall, 2),
           "batch_json_wall_time_s": b["wall_time_s"], "sim_time_s": round(b["sim_time_s"], 1),
           "per_run_wall_s": round(wall / runs, 3), "extrapolated_1000_runs_min": round(wall / runs * 1000 / 60, 1)}
    if scheduler is None:  # the pool's workers are this process's children: their CPU time is counted
        out["per_run_cpu_s"] = round(cpu / runs, 3)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper-single.yaml"))
    ap.add_argument("--repeat", type=int, default=3, help="missions timed (best is reported)")
    ap.add_argument("--batch", type=int, default=0, help="also time a batch of this many runs")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--scheduler", default=None, help="time the batch on this Dask scheduler ('local': one here)")
    ap.add_argument("--engines", type=int, default=0, help="time an N-run batch on the pool and on a local Dask cluster")
    ap.add_argument("--profile", action="store_true", help="also cProfile one mission (top functions by own time)")
    args = ap.parse_args(argv)
    import os

    out = {"machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}",
           "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()]}
    scenario = load_scenario(args.scenario, ["planner.k_stable=50"])
    if args.repeat:
        bare, runs = [bare_jsbsim_x()], []
        for _ in range(args.repeat):
            runs.append(timed_mission(scenario))
            bare.append(bare_jsbsim_x())
        # Each mission against the mean of the bare timings just before and just after it.
        ratios = [r["realtime_factor"] / (0.5 * (bare[i] + bare[i + 1])) for i, r in enumerate(runs)]
        best = max(range(len(runs)), key=lambda i: ratios[i])
        out.update({"mission": runs[best], "mission_realtime_factors": [r["realtime_factor"] for r in runs],
                    "bare_jsbsim_x": [round(b, 1) for b in bare],
                    "ratio_to_bare_jsbsim": [round(x, 3) for x in ratios],
                    "best_ratio_to_bare_jsbsim": round(ratios[best], 3),
                    "median_ratio_to_bare_jsbsim": round(float(np.median(ratios)), 3)})
    if args.profile:
        out["profile_top_own_time"] = profile_mission(scenario)
    if args.batch:
        out["batch"] = timed_batch(args.scenario, args.batch, args.jobs, args.scheduler)
    if args.engines:
        small = ["budget.search_s=120"]  # short runs: where an engine's startup shows
        out["engines"] = {"overrides": small,
                          "pool": timed_batch(args.scenario, args.engines, args.jobs, None, small),
                          "dask_local": timed_batch(args.scenario, args.engines, args.jobs, "local", small)}
    out["load_average_1_5_15_after"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
