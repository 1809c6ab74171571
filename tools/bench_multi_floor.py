"""How often can one phone of paper-multi be located if the aircraft served it alone?

paper-multi asks all three phones to be located (90 % region below `planner.bayes.region_m2`)
within its 30-minute budget. This bench flies, for each of its devices, the same scenario with
that device alone (same channel, same budget, the Bayesian planner giving it all the flight
time), and reports the share of seeds whose region shrinks below the stop size by the budget
and by a third of it. A planner that shares the flight between three phones does no better
for any of them than this, and all three are located only when each is, so the smallest of the
three shares bounds the all-located share from above.

    python tools/bench_multi_floor.py --runs 50 --jobs 2 > floor.json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper-multi.yaml"


def _one(job: tuple[int, int, str]) -> dict:
    from cosim.cosim import run_mission
    from cosim.scenario import load_scenario

    device, seed, out = job
    base = load_scenario(str(SCENARIO), ("planner.method=bayes",))
    alone = replace(base, devices=(base.devices[device],), planner=replace(base.planner, multi="single"))
    summary = run_mission(alone.with_seed(seed), Path(out), full_logs=False, plots=False)
    dev = summary["devices"][0]
    return {"device": device, "seed": seed, "t_region_below_s": dev.get("t_region_below_s"),
            "region90_m2": dev.get("region90_m2"), "error_m": dev["error_m"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=50, help="seeds per device (seed0, seed0+1, ...)")
    p.add_argument("--seed0", type=int, default=1)
    p.add_argument("--jobs", type=int, default=2)
    args = p.parse_args(argv)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")

    from cosim.scenario import load_scenario

    base = load_scenario(str(SCENARIO), ("planner.method=bayes",))
    budget_s = base.budget.search_s
    with tempfile.TemporaryDirectory() as tmp:
        jobs = [(k, args.seed0 + i, f"{tmp}/d{k}_{i}") for k in range(len(base.devices)) for i in range(args.runs)]
        with mp.get_context("spawn").Pool(max(1, args.jobs)) as pool:
            rows = list(pool.imap_unordered(_one, jobs))

    out = {"scenario": base.name, "region_m2": base.planner.bayes.region_m2, "budget_s": budget_s,
           "runs_per_device": args.runs, "seed0": args.seed0, "devices": []}
    share_full = []
    for k, spec in enumerate(base.devices):
        t = np.array([np.inf if r["t_region_below_s"] is None else r["t_region_below_s"]
                      for r in rows if r["device"] == k])
        region = np.array([r["region90_m2"] for r in rows if r["device"] == k], float)
        share_full.append(float(np.mean(t <= budget_s)))
        out["devices"].append({
            "mac": spec.mac, "eirp_dbm": spec.eirp_dbm, "probe_dt_s": spec.probe.dt_s,
            "located_by_budget": round(share_full[-1], 3),
            "located_by_third_of_budget": round(float(np.mean(t <= budget_s / 3)), 3),
            "median_final_region_m2": round(float(np.median(region)), 0),
            "median_error_m": round(float(np.median([r["error_m"] for r in rows if r["device"] == k])), 1),
        })
    out["all_located_at_most"] = round(float(min(share_full)), 3)
    json.dump(out, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
