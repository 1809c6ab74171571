"""Benchmark what the failsafes and the geofences cost; prints JSON.

    python tools/bench_failsafe.py [--sim-seconds 120] [--repeats 3]

1. vehicle: the real Vehicle stepped 1/60 s at a time (bare JSBSim + autopilot), then with
   the MavlinkVehicle endpoint ticked after every step with its failsafes at their defaults
   (all off), then with every failsafe armed (GCS heartbeat, battery levels by voltage and
   capacity, the fence with every FENCE_TYPE and a 64-vertex inclusion polygon): real-time
   factors, the ratio of each to the bare vehicle, and the time inside Failsafes.update per
   check (10 Hz).
2. latency (lock-stepped, deterministic): how long after its cause each failsafe fires, on the
   vehicle clock, against what its parameters ask: heartbeat loss (FS_SHORT_TIMEOUT 2 s,
   FS_LONG_TIMEOUT 20 s), critical voltage held BATT_LOW_TIMER 3 s, GPS loss with
   FS_LONG_TIMEOUT 10 s, and how far past a polygon edge the fence catches the aircraft.
3. geofence: CommandFence.check per proposal, inside and outside (clipped by bisection), with
   the area only and with a 64-vertex vehicle polygon.
Fastest of --repeats interleaved runs (the machine is shared). Wall time is
time.perf_counter (benchmarks only; never in logic).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from cosim.geo import GeoOrigin
from cosim.onboard.geofence import POLYGON_INCLUSION, CommandFence
from cosim.sim.flight.vehicle import Vehicle
from cosim.sim.mavlink.endpoint import MavlinkVehicle

ORIGIN = GeoOrigin(46.5, 6.6, 400.0)
N_VERTICES = 64


def _polygon_en(radius_m: float = 900.0, centre=(350.0, 300.0)) -> list[tuple[float, float]]:
    return [(centre[0] + radius_m * math.cos(2 * math.pi * k / N_VERTICES),
             centre[1] + radius_m * math.sin(2 * math.pi * k / N_VERTICES)) for k in range(N_VERTICES)]


def _arm_everything(mv: MavlinkVehicle) -> None:
    p = mv.failsafe_params
    for name, value in (("FS_GCS_ENABL", 1), ("FS_LONG_ACTN", 1), ("BATT_LOW_VOLT", 9.0), ("BATT_CRT_VOLT", 8.0),
                        ("BATT_LOW_MAH", 10.0), ("BATT_CRT_MAH", 5.0), ("FENCE_TYPE", 15), ("FENCE_ACTION", 0),
                        ("FENCE_ALT_MAX", 500), ("FENCE_RADIUS", 5000), ("FENCE_ENABLE", 1)):
        p.set(name, value)
    items = []
    for e, n in _polygon_en():
        lat, lon, _ = ORIGIN.to_geodetic(e, n, 0.0)
        items.append((POLYGON_INCLUSION, mavlink2.MAV_FRAME_GLOBAL, int(lat * 1e7), int(lon * 1e7), 0.0,
                      float(N_VERTICES), 0.0, 0.0, 0.0))
    assert mv.set_fence(items) == mavlink2.MAV_MISSION_ACCEPTED


def _fly(sim_seconds: float, variant: str) -> tuple[float, float, int]:
    """-> (wall s, wall s inside Failsafes.update, checks run)."""
    vehicle = Vehicle(ORIGIN, (200.0, 200.0, 80.0, 0.0), seed=1)
    mv = None
    inside = [0.0, 0]
    if variant != "vehicle_only":
        mv = MavlinkVehicle(vehicle, None, np.random.default_rng(1))
        if variant == "all_armed":
            _arm_everything(mv)
            mv.failsafes.heard_heartbeat(0.0)
        fs = mv.failsafes
        update = fs.update

        def timed(*a):
            due = fs.due(a[0])
            t1 = time.perf_counter()
            update(*a)
            if due:
                inside[0] += time.perf_counter() - t1
                inside[1] += 1
        fs.update = timed
    ticks = int(round(sim_seconds * 60))
    t0 = time.perf_counter()
    for _ in range(ticks):
        vehicle.step(2)
        if mv is not None:
            if variant == "all_armed" and mv.failsafes.due(vehicle.t_s):
                mv.failsafes.heard_heartbeat(vehicle.t_s)   # a GCS heartbeating: armed, never firing
            mv.tick()
    return time.perf_counter() - t0, inside[0], inside[1]


def bench_vehicle(sim_seconds: float, repeats: int) -> dict:
    best: dict[str, tuple] = {}
    for _ in range(repeats):
        for name in ("vehicle_only", "endpoint_failsafes_default", "all_armed"):
            run = _fly(sim_seconds, name)
            if name not in best or run[0] < best[name][0]:
                best[name] = run
    bare = best["vehicle_only"][0]
    out = {"sim_seconds": sim_seconds, "repeats": repeats}
    for name, (wall, inside, checks) in best.items():
        row = {"wall_s": round(wall, 3), "realtime_factor": round(sim_seconds / wall, 1),
               "ratio_to_bare_vehicle": round(bare / wall, 3)}
        if checks:
            row["failsafe_checks"] = checks
            row["us_per_check"] = round(inside / checks * 1e6, 1)
            row["failsafe_share_of_wall"] = round(inside / wall, 4)
        out[name] = row
    return out


def _served(**params):
    """Vehicle + endpoint + a GCS peer (sysid 255) on a memory pipe; params set by ArduPlane name."""
    from cosim.onboard.mavlink.transport import memory_pipe

    vehicle = Vehicle(ORIGIN, (200.0, 200.0, 80.0, 90.0), seed=2)
    mine, theirs = memory_pipe(lambda: vehicle.t_s)
    mv = MavlinkVehicle(vehicle, theirs, np.random.default_rng(2))
    gcs = mavlink2.MAVLink(mine, srcSystem=255, srcComponent=190)
    for name, value in params.items():
        mv.failsafe_params.set(name, value)
    return vehicle, mv, gcs, mine


def _run_until(vehicle, mv, gcs, end, text: str, limit_s: float, heartbeat: bool) -> float | None:
    """Step until a failsafe event containing `text`; its vehicle time, None past limit_s."""
    t_hb = -1.0
    while vehicle.t_s < limit_s:
        vehicle.step(2)
        if heartbeat and vehicle.t_s - t_hb >= 1.0:
            gcs.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            t_hb = vehicle.t_s
        mv.tick()
        end.read()
        for t, said in mv.failsafes.events:
            if text in said:
                return t
    return None


def bench_latency() -> dict:
    out = {}
    vehicle, mv, gcs, end = _served(FS_GCS_ENABL=1, FS_SHORT_ACTN=1, FS_SHORT_TIMEOUT=2, FS_LONG_ACTN=1,
                                    FS_LONG_TIMEOUT=20)
    _run_until(vehicle, mv, gcs, end, "never", 10.0, heartbeat=True)
    heard = mv.failsafes.last_heartbeat_s    # the vehicle time the last heartbeat arrived
    t_short = _run_until(vehicle, mv, gcs, end, "GCS Short Failsafe", 60.0, heartbeat=False)
    t_long = _run_until(vehicle, mv, gcs, end, "GCS Failsafe On", 60.0, heartbeat=False)
    out["heartbeat"] = {"short_timeout_s": 2.0, "short_after_s": round(t_short - heard, 3),
                        "long_timeout_s": 20.0, "long_after_s": round(t_long - heard, 3),
                        "mode_after_long": int(mv.autopilot.mode)}
    vehicle, mv, gcs, end = _served(BATT_CRT_VOLT=10.6, BATT_LOW_TIMER=3, BATT_FS_CRT_ACT=1)
    _run_until(vehicle, mv, gcs, end, "never", 5.0, heartbeat=True)
    mv.set_battery_sag(2.0)
    t0 = vehicle.t_s
    t = _run_until(vehicle, mv, gcs, end, "Battery 1 is critical", 30.0, heartbeat=True)
    out["battery_critical_voltage"] = {"timer_s": 3.0, "after_s": round(t - t0, 3), "mode": int(mv.autopilot.mode)}
    vehicle, mv, gcs, end = _served(FS_LONG_ACTN=1, FS_LONG_TIMEOUT=10)
    _run_until(vehicle, mv, gcs, end, "never", 5.0, heartbeat=True)
    mv.set_gps_available(False)
    t0 = vehicle.t_s
    t = _run_until(vehicle, mv, gcs, end, "GPS Failsafe On", 40.0, heartbeat=True)
    err = math.hypot(*vehicle.nav_error_en_m)
    out["gps_loss"] = {"timeout_s": 10.0, "after_s": round(t - t0, 3), "mode": int(mv.autopilot.mode),
                       "dead_reckoning_error_m_at_action": round(err, 2)}
    vehicle, mv, gcs, end = _served(FENCE_ENABLE=1, FENCE_TYPE=4, FENCE_ACTION=1)
    edge_e = 400.0
    items = []
    for e, n in ((-1000.0, -1000.0), (edge_e, -1000.0), (edge_e, 1000.0), (-1000.0, 1000.0)):
        lat, lon, _ = ORIGIN.to_geodetic(e, n, 0.0)
        items.append((mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mavlink2.MAV_FRAME_GLOBAL,
                      int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, 4.0, 0.0, 0.0, 0.0))
    mv.set_fence(items)
    mv.autopilot.guided((1500.0, 200.0), 60.0)
    t = _run_until(vehicle, mv, gcs, end, "Polygon fence breached", 200.0, heartbeat=True)
    out["polygon_fence"] = {"breach_past_edge_m": round(vehicle.position_enu()[0] - edge_e, 2),
                            "at_t_s": round(t, 2), "mode": int(mv.autopilot.mode)}
    return out


def bench_geofence(n: int = 2000) -> dict:
    rng = np.random.default_rng(1)
    area = CommandFence((700.0, 600.0), 100.0)
    vehicle = CommandFence((700.0, 600.0), 100.0)
    vehicle.set_vehicle_fence([(POLYGON_INCLUSION, n_ / 1e3, e / 1e3, N_VERTICES) for e, n_ in _polygon_en(500.0)],
                              lambda lat, lon: (lon * 1e3, lat * 1e3))   # "degrees" of 1 km: a plain map
    assert len(vehicle.inclusion_polygons) == 1
    out = {}
    for fname, fence in (("area_only", area), ("area_and_64_vertex_polygon", vehicle)):
        for where, lo, hi in (("inside", 150.0, 450.0), ("outside", 900.0, 1500.0)):
            pts = rng.uniform(lo, hi, size=(n, 2))
            t0 = time.perf_counter()
            kinds = [fence.check((float(e), float(nn)), 60.0).kind for e, nn in pts]
            dt = time.perf_counter() - t0
            out[f"{fname}_{where}"] = {"us_per_check": round(dt / n * 1e6, 1),
                                       "verdicts": {k: kinds.count(k) for k in sorted(set(kinds))}}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-seconds", type=float, default=120.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    out = {"machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine()},
           "vehicle": bench_vehicle(args.sim_seconds, args.repeats), "latency": bench_latency(),
           "geofence": bench_geofence()}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
