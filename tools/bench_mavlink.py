"""Benchmark the MAVLink layer; prints JSON.

    python tools/bench_mavlink.py [--sim-seconds 120] [--repeats 3]

1. codec: messages per second encoded by the vehicle endpoint's MAVLink object,
   carried by the in-memory pipe and decoded into typed events by `Link.poll`
   (a telemetry mix: GLOBAL_POSITION_INT, GPS_RAW_INT, ATTITUDE, VFR_HUD, SYS_STATUS).
2. tick: the cost the MAVLink layer adds to the lock-stepped co-simulation:
   the real Vehicle stepped 1/60 s at a time for `--sim-seconds`, bare and then with
   `MavlinkVehicle.tick()` + `Link.poll()` after every step, at the default stream
   rates and at a lean set, and - as the co-simulation runs it - every
   AIRFRAME_STEPS_PER_TICK steps with the rates the onboard mission requests. The time inside tick()+poll()
   is reported per simulated second and per tick; totals as real-time factors
   (fastest of --repeats interleaved runs: the machine is shared).
Wall time is measured with time.perf_counter (benchmarks only; never in logic).
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.cosim import AIRFRAME_STEPS_PER_TICK
from cosim.geo import GeoOrigin
from cosim.onboard.mavlink.link import Link
from cosim.onboard.mavlink.transport import memory_pipe
from cosim.sim.mavlink.endpoint import MavlinkVehicle
from cosim.sim.flight.vehicle import Vehicle

ORIGIN = GeoOrigin(46.5, 6.6, 400.0)
LEAN_RATES_HZ = {"GLOBAL_POSITION_INT": 2.0, "GPS_RAW_INT": 5.0, "ATTITUDE": 0.0, "VFR_HUD": 1.0,
                 "SYS_STATUS": 1.0, "MISSION_CURRENT": 1.0, "NAV_CONTROLLER_OUTPUT": 0.0,
                 "BATTERY_STATUS": 1.0, "WIND": 1.0, "SYSTEM_TIME": 0.0}


def bench_codec(n_rounds: int = 4000) -> dict:
    clock = {"t": 0.0}
    onboard, far = memory_pipe(lambda: clock["t"])
    vehicle = mavlink2.MAVLink(far, srcSystem=1, srcComponent=1)
    link = Link(onboard)
    vehicle.heartbeat_send(mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 129, 12, 4)
    link.poll()
    events = 0
    t0 = time.perf_counter()
    for i in range(n_rounds):
        ms = i * 50
        vehicle.global_position_int_send(ms, 465000000 + i, 66000000 + i, 480000, 80000, 1500, 200, -10, 9000)
        vehicle.gps_raw_int_send(ms * 1000, 3, 465000000 + i, 66000000 + i, 480000, 90, 150, 1580, 9000, 12,
                                 480000, 1200, 2000, 100, 0, 0)
        vehicle.attitude_send(ms, 0.1, 0.02, 1.5, 0.01, 0.0, 0.05)
        vehicle.vfr_hud_send(15.8, 16.1, 90, 45, 480.0, 0.1)
        vehicle.sys_status_send(0, 0, 0, 200, 12100, 250, 90, 0, 0, 0, 0, 0, 0)
        clock["t"] = ms / 1000.0
        events += len(link.poll())
    dt = time.perf_counter() - t0
    n = 5 * n_rounds
    return {"messages": n, "events": events, "wall_s": round(dt, 4), "messages_per_s": round(n / dt),
            "us_per_message_encode_decode": round(dt / n * 1e6, 2)}


def _fly(sim_seconds: float, rates_hz: dict | None, with_mavlink: bool,
         steps_per_tick: int = 2) -> tuple[float, float, int, int]:
    """-> (total wall s, wall s inside tick()+poll(), ticks, messages both ways)."""
    vehicle = Vehicle(ORIGIN, (200.0, 200.0, 80.0, 0.0), seed=1)
    mav = link = None
    if with_mavlink:
        a, b = memory_pipe(lambda: vehicle.t_s)
        mav = MavlinkVehicle(vehicle, b, np.random.default_rng(1), rates_hz=rates_hz)
        link = Link(a)
    ticks = int(round(sim_seconds * 120 / steps_per_tick))
    clock = time.perf_counter
    inside = 0.0
    t0 = clock()
    for _ in range(ticks):
        vehicle.step(steps_per_tick)
        if with_mavlink:
            t1 = clock()
            mav.tick()
            link.poll()
            inside += clock() - t1
    dt = clock() - t0
    return dt, inside, ticks, (mav.sent + link.sent) if with_mavlink else 0


def bench_tick(sim_seconds: float, repeats: int) -> dict:
    """Each variant `repeats` times, interleaved; the fastest run of each (the machine is shared)."""
    variants = {"vehicle_only": (None, False, 2), "default_rates": (None, True, 2),
                "lean_rates": (LEAN_RATES_HZ, True, 2), "vehicle_only_cosim_tick": (None, False, AIRFRAME_STEPS_PER_TICK),
                "mission_rates_cosim_tick": (_mission_rates(), True, AIRFRAME_STEPS_PER_TICK)}
    best: dict[str, tuple] = {}
    for _ in range(repeats):
        for name, (rates, with_mav, steps) in variants.items():
            run = _fly(sim_seconds, rates, with_mav, steps)
            if name not in best or run[0] < best[name][0]:
                best[name] = run
    out = {"sim_seconds": sim_seconds, "repeats": repeats}
    for name in ("vehicle_only", "vehicle_only_cosim_tick"):
        wall, _, ticks, _ = best[name]
        out[name] = {"wall_s": round(wall, 3), "realtime_factor": round(sim_seconds / wall, 1), "ticks": ticks}
    for name in ("default_rates", "lean_rates", "mission_rates_cosim_tick"):
        wall, inside, ticks, n = best[name]
        out[name] = {"wall_s": round(wall, 3), "realtime_factor": round(sim_seconds / wall, 1), "ticks": ticks,
                     "messages_per_sim_s": round(n / sim_seconds, 1),
                     "mavlink_ms_per_sim_s": round(inside / sim_seconds * 1e3, 3),
                     "mavlink_us_per_tick": round(inside / ticks * 1e6, 2)}
    out["lean_rates"]["rates_hz"] = LEAN_RATES_HZ
    out["mission_rates_cosim_tick"]["rates_hz"] = _mission_rates()
    return out


def _mission_rates() -> dict:
    """The rates the onboard mission asks for (cosim.onboard.mission), on top of the vehicle's defaults."""
    from cosim.onboard.mission import MissionConfig

    return dict(MissionConfig.__dataclass_fields__["stream_rates_hz"].default_factory())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-seconds", type=float, default=120.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    result = {"machine": f"{platform.machine()}, Python {platform.python_version()}",
              "codec": bench_codec(), "tick": bench_tick(args.sim_seconds, args.repeats)}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
