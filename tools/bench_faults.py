"""The fault matrix: every fault class x N seeds of a scenario, beside the fault-free run.

    python tools/bench_faults.py [--scenario scenarios/paper-single.yaml] [--seeds 20] [--jobs 2]
                                 [--classes link_loss_30s,gps_loss] [--out /tmp/bench_faults]

Each class is one entry of the scenario's `faults:` list, put in mid-search (FAULT_CLASSES), on an
aircraft set up with VEHICLE_PARAMS (RTL after 60 s without the companion's heartbeat). Per
class it prints, as JSON: runs; `home_or_failsafe` - the aircraft came back over home, or is flying
its failsafe action (RTL) at the end of the run - and `reserve_kept` (the battery above its
reserve at the end), both to be every run; `crashes` - runs that raised (0); `frames_lost` - frames
the sniffer delivered that are not in packets.csv (0); the localisation error (median and mean,
m) beside the fault-free run on the same seeds; how the searches ended; and what the onboard side
did (link outages waited through, frames flagged without a trustworthy position, invalid frames
refused, failsafes seen, restarts resumed). Worker processes run at nice 10.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

SEARCH_START_S = 300.0  # paper-single: the scan is over at about 200 s, the search converges at 450-600 s
FAULT_CLASSES = {
    "link_loss_30s": {"kind": "link_loss", "start_s": SEARCH_START_S, "duration_s": 30},
    "link_loss_to_vehicle_45s": {"kind": "link_loss", "start_s": SEARCH_START_S, "duration_s": 45,
                                 "direction": "to_vehicle"},
    "link_loss_from_vehicle_60s": {"kind": "link_loss", "start_s": SEARCH_START_S, "duration_s": 60,
                                   "direction": "from_vehicle"},
    "link_loss_long_240s": {"kind": "link_loss", "start_s": SEARCH_START_S, "duration_s": 240},
    "packet_loss_30pct": {"kind": "packet_loss", "start_s": 100, "duration_s": 600, "percent": 30},
    "latency_0.5s_jitter_0.3s": {"kind": "latency", "start_s": 100, "duration_s": 600, "latency_s": 0.5,
                                 "jitter_s": 0.3},
    "reorder_30pct": {"kind": "reorder", "start_s": 100, "duration_s": 600, "percent": 30},
    "corrupt_5pct": {"kind": "corrupt", "start_s": 100, "duration_s": 600, "percent": 5},
    "gps_loss_30s": {"kind": "gps_loss", "start_s": SEARCH_START_S, "duration_s": 30},
    "gps_glitch_40m_30s": {"kind": "gps_glitch", "start_s": SEARCH_START_S, "duration_s": 30, "offset_m": 40},
    "sniffer_stall_60s": {"kind": "sniffer_stall", "start_s": SEARCH_START_S, "duration_s": 60},
    "sniffer_garbage_5hz": {"kind": "sniffer_garbage", "start_s": 100, "duration_s": 600, "rate_hz": 5},
    "battery_capacity_loss_40pct": {"kind": "battery_capacity_loss", "start_s": SEARCH_START_S,
                                    "duration_s": 1, "percent": 40},
    "voltage_sag_1.5v_120s": {"kind": "voltage_sag", "start_s": SEARCH_START_S, "duration_s": 120, "sag_v": 1.5},
    "gust_18mps_20s": {"kind": "gust", "start_s": SEARCH_START_S, "duration_s": 20, "amplitude_mps": 18},
    "onboard_restart_20s": {"kind": "onboard_restart", "start_s": SEARCH_START_S, "duration_s": 20},
}
# The aircraft as its user would set it up (docs/failsafes.md): the companion's heartbeat watched,
# RTL after FS_LONG_TIMEOUT without it; the same in every class and in the fault-free runs.
VEHICLE_PARAMS = "{FS_GCS_ENABL: 1, FS_SHORT_ACTN: 0, FS_LONG_ACTN: 1, FS_LONG_TIMEOUT: 60}"
HOME_MARGIN_M = 40.0  # the mission's own "back over home": within the loiter radius plus this


def _flow(d: dict) -> str:
    return "{" + ", ".join(f"{k}: {v}" for k, v in d.items()) + "}"


def one_run(job: tuple) -> dict:
    scenario_path, cls, seed, out_root = job
    from cosim.cosim import run_mission
    from cosim.scenario import load_scenario

    overrides = [f"seed={seed}", f"vehicle_params={VEHICLE_PARAMS}"]
    if cls != "none":
        overrides.append(f"faults=[{_flow(FAULT_CLASSES[cls])}]")
    out = Path(out_root) / cls / f"seed{seed}"
    try:
        scenario = load_scenario(scenario_path, overrides)
        s = run_mission(scenario, out, full_logs=False, plots=False)
    except Exception:  # a crash of the co-simulation or the onboard process: counted, not hidden
        return {"cls": cls, "seed": seed, "crash": traceback.format_exc(limit=4)}
    f = s.get("faults", {})
    veh = f.get("vehicle", {})
    radius = scenario.flight.loiter_radius_m
    in_failsafe = veh.get("final_mode") == "RTL" and veh.get("distance_from_home_m", 1e9) <= radius + HOME_MARGIN_M
    dev = s["devices"][0]
    onboard = f.get("onboard", {})
    return {"cls": cls, "seed": seed, "crash": None, "home": s["home_reached"], "in_failsafe": in_failsafe,
            "reserve_kept": s["energy"]["reserve_kept"], "error_m": dev["error_m"], "terminated": s["terminated"],
            # A fault-free run's summary has no packets.csv count: frames heard less frames kept.
            "frames_lost": f["frames"]["lost"] if f else s["frames"]["heard"] - s["frames"]["kept"],
            "frames_delivered": f["frames"]["sniffer_delivered"] if f else s["frames"]["heard"],
            "outages": len(onboard.get("link_outages", [])), "flagged": sum(onboard.get("frames_flagged", {}).values()),
            "invalid": sum(onboard.get("frames_invalid", {}).values()), "failsafes": len(onboard.get("failsafes", [])),
            "restarts": onboard.get("restarts", 0), "sim_time_s": s["sim_time_s"],
            "final_mode": veh.get("final_mode")}


def _init_worker() -> None:
    os.nice(10)


def summarise(rows: list[dict], base: dict[int, dict]) -> dict:
    ok = [r for r in rows if r["crash"] is None]
    errs = [r["error_m"] for r in ok if r["error_m"] is not None]
    base_errs = [base[r["seed"]]["error_m"] for r in ok if r["seed"] in base and base[r["seed"]].get("error_m") is not None]
    ends: dict[str, int] = {}
    for r in ok:
        ends[r["terminated"]] = ends.get(r["terminated"], 0) + 1
    return {
        "runs": len(rows),
        "home_or_failsafe": sum(1 for r in ok if r["home"] or r["in_failsafe"]),
        "reserve_kept": sum(1 for r in ok if r["reserve_kept"]),
        "crashes": len(rows) - len(ok),
        "frames_lost": sum(r["frames_lost"] for r in ok),
        "frames_delivered": sum(r["frames_delivered"] for r in ok),
        "error_median_m": round(statistics.median(errs), 1) if errs else None,
        "error_mean_m": round(statistics.fmean(errs), 1) if errs else None,
        "fault_free_error_median_m": round(statistics.median(base_errs), 1) if base_errs else None,
        "fault_free_error_mean_m": round(statistics.fmean(base_errs), 1) if base_errs else None,
        "no_estimate": sum(1 for r in ok if r["error_m"] is None),
        "terminated": dict(sorted(ends.items())),
        "link_outages_waited": sum(r["outages"] for r in ok),
        "frames_flagged": sum(r["flagged"] for r in ok),
        "frames_invalid_refused": sum(r["invalid"] for r in ok),
        "failsafes_seen": sum(r["failsafes"] for r in ok),
        "restarts_resumed": sum(r["restarts"] for r in ok),
        "crash_examples": [r["crash"].strip().splitlines()[-1] for r in rows if r["crash"]][:3],
    }


def markdown(out: dict) -> str:
    """The matrix as the table of docs/benchmarks.md."""
    head = ("| class | runs | home or in failsafe | reserve kept | crashes | frames lost / delivered | error median (mean) m "
            "| fault-free same seeds | endings | what the onboard side did |\n|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for name, c in [("none (fault-free)", out["fault_free"]), *out["classes"].items()]:
        did = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in (
            ("link_outages_waited", c["link_outages_waited"]), ("frames_flagged", c["frames_flagged"]),
            ("frames_invalid_refused", c["frames_invalid_refused"]), ("failsafes_seen", c["failsafes_seen"]),
            ("restarts_resumed", c["restarts_resumed"])) if v)
        ends = ", ".join(f"{k} {v}" for k, v in c["terminated"].items())
        lines.append(f"| {name} | {c['runs']} | {c['home_or_failsafe']} | {c['reserve_kept']} | {c['crashes']} | "
                     f"{c['frames_lost']} / {c['frames_delivered']} | {c['error_median_m']} ({c['error_mean_m']}) | "
                     f"{c['fault_free_error_median_m']} ({c['fault_free_error_mean_m']}) | {ends} | {did or '-'} |")
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="scenarios/paper-single.yaml")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--classes", default=",".join(FAULT_CLASSES))
    ap.add_argument("--out", default="/tmp/bench_faults")
    ap.add_argument("--markdown", help="also write the matrix as a markdown table to this file")
    ap.add_argument("--rows", help="JSON-lines file of the runs, one per line as each ends; the runs already "
                                   "in it are not flown again (a long matrix survives an interruption)")
    args = ap.parse_args(argv)
    classes = [c for c in args.classes.split(",") if c]
    unknown = [c for c in classes if c not in FAULT_CLASSES]
    if unknown:
        print(f"bench_faults: unknown class {unknown[0]} (known: {', '.join(FAULT_CLASSES)})", file=sys.stderr)
        return 2
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    # Seed by seed across the classes: an interrupted matrix has every class on the same seeds.
    jobs = [(args.scenario, c, s, args.out) for s in seeds for c in ["none", *classes]]
    t0 = time.perf_counter()
    rows = []
    if args.rows and Path(args.rows).is_file():
        first = {}
        for line in Path(args.rows).read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                first.setdefault((r["cls"], r["seed"]), r)
        rows = list(first.values())
        done = {(r["cls"], r["seed"]) for r in rows}
        jobs = [j for j in jobs if (j[1], j[2]) not in done]
    with ProcessPoolExecutor(max_workers=args.jobs, initializer=_init_worker) as pool:
        for row in pool.map(one_run, jobs):
            rows.append(row)
            if args.rows:
                with open(args.rows, "a") as fh:
                    fh.write(json.dumps(row) + "\n")
    wanted = {(c, s) for c in ["none", *classes] for s in seeds}
    rows = [r for r in rows if (r["cls"], r["seed"]) in wanted]
    base = {r["seed"]: r for r in rows if r["cls"] == "none" and r["crash"] is None}
    out = {"scenario": args.scenario, "seeds": [seeds.start, seeds.stop - 1], "jobs": args.jobs,
           "vehicle_params": VEHICLE_PARAMS,
           "wall_s": round(time.perf_counter() - t0, 1),
           "fault_free": summarise([r for r in rows if r["cls"] == "none"], base),
           "classes": {c: {"fault": FAULT_CLASSES[c], **summarise([r for r in rows if r["cls"] == c], base)}
                       for c in classes}}
    print(json.dumps(out, indent=1))
    if args.markdown:
        Path(args.markdown).write_text(markdown(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
