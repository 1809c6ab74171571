"""The live page's data endpoint with a 2-hour run loaded: how long /data takes to answer.

    python tools/bench_live.py                  # flies the 2-hour run first (minutes), prints JSON
    python tools/bench_live.py --run-dir DIR    # a run folder flown before (e.g. by a previous call)

The run: paper-multi's area and phones with the Bayesian locator, its search held
for 7200 s (the region stop rule out of reach, a 300 Wh battery), with the live
page's heat maps. Its real-time factor is given with bare JSBSim's measured in the
same process (the project's yardstick for speed). Then the page's server
(cosim.app.live.LiveServer) is started on it and asked over HTTP, as the page asks:

- full: the whole run (a page opened on it, or `cosim view`), after the folder is read;
- poll: a live poll (the counts the page has, a few rows new);
- read_whole_run_ms: reading the whole folder at once, which no answer waits for (`--live`
  reads the logs every 0.5 s as they grow, `cosim view` reads the folder before serving).

Times are wall milliseconds, median and max of `--repeat` answers each.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

HELD = ["budget.search_s=7200", "battery.capacity_wh=300", "planner.method=bayes", "planner.bayes.region_m2=1"]


def fly(run_dir: Path) -> dict:
    from cosim.cosim import run_mission
    from cosim.scenario import load_scenario

    scenario = load_scenario(ROOT / "scenarios" / "paper-multi.yaml", HELD)
    t0 = time.perf_counter()
    summary = run_mission(scenario, run_dir, plots=False, heatmaps=True)
    return {"scenario": "paper-multi", "overrides": HELD, "sim_time_s": summary["sim_time_s"],
            "search_time_s": summary["search_time_s"], "wall_s": round(time.perf_counter() - t0, 1),
            "realtime_factor": summary["realtime_factor"]}


def _get(url: str) -> tuple[float, int]:
    t0 = time.perf_counter()
    with urllib.request.urlopen(url) as r:
        body = r.read()
    return (time.perf_counter() - t0) * 1000.0, len(body)


def _stats(samples: list[tuple[float, int]]) -> dict:
    ms = [s[0] for s in samples]
    return {"median_ms": round(statistics.median(ms), 2), "max_ms": round(max(ms), 2), "bytes": samples[-1][1],
            "n": len(ms)}


def measure(run_dir: Path, repeat: int) -> dict:
    from cosim.app.live import LiveServer, RunFeed

    out = {}
    t0 = time.perf_counter()
    RunFeed(run_dir).refresh()
    out["read_whole_run_ms"] = round((time.perf_counter() - t0) * 1000.0, 1)
    server = LiveServer(run_dir, "127.0.0.1:0")
    server.feed.refresh()
    server.start()
    try:
        full = [_get(server.url + "data") for _ in range(repeat)]
        counts = json.loads(urllib.request.urlopen(server.url + "data").read())["counts"]
        few = {k: max(0, v - 5) for k, v in counts.items()}  # a poll: five new rows of each kind
        query = "&".join(f"{k}={v}" for k, v in few.items())
        poll = [_get(server.url + "data?" + query) for _ in range(repeat)]
        out["full"], out["poll"] = _stats(full), _stats(poll)
        out["rows"] = counts
    finally:
        server.stop()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-dir", type=Path, default=None, help="use this run folder (default: fly one into runs/)")
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    from tools.bench_locate import _bare_jsbsim_rate

    result = {"machine": platform.machine(), "python": platform.python_version(),
              "date": time.strftime("%Y-%m-%d", time.gmtime())}
    run_dir = args.run_dir
    if run_dir is None or not (run_dir / "summary.json").exists():
        run_dir = run_dir or ROOT / "runs" / "bench-live-2h"
        bare = _bare_jsbsim_rate(30.0)
        result["run"] = fly(run_dir)
        result["run"]["bare_jsbsim_x"] = round(bare, 1)
        result["run"]["ratio_to_bare_jsbsim"] = round(result["run"]["realtime_factor"] / bare, 3)
    result["run_dir"] = str(run_dir)
    result["endpoint"] = measure(run_dir, args.repeat)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
