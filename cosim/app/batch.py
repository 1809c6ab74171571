"""Monte Carlo over seeds: many closed-loop missions in a process pool.

Each run is the same lock-step co-simulation `cosim run` performs, with the
scenario's seed replaced by seed0 + i. The batch aggregates the first device's
error against time on a 10 s grid (a run that has finished keeps its final
estimate, as the aircraft would report it), and writes `batch.json`, the
paper's error-bar figure and ten trajectories.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.scenario import Scenario, load_scenario


@dataclass(frozen=True)
class _Job:
    scenario_path: str
    overrides: tuple[str, ...]
    seed: int
    out_dir: str
    full_logs: bool


def _run_one(job: _Job) -> dict:
    from cosim.cosim import run_mission

    scenario = load_scenario(job.scenario_path, job.overrides).with_seed(job.seed)
    return run_mission(scenario, Path(job.out_dir), full_logs=job.full_logs, plots=False)


def _progress(done: int, total: int, started: float, stream=sys.stderr) -> None:
    width = 30
    filled = int(width * done / total)
    elapsed = time.monotonic() - started
    eta = elapsed / done * (total - done) if done else 0.0
    line = (f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total} runs, "
            f"{elapsed:5.0f} s elapsed, ~{eta:4.0f} s left")
    if stream.isatty():
        stream.write("\r" + line + ("\n" if done == total else ""))
    elif done == total or done % max(1, total // 10) == 0:
        stream.write(line + "\n")  # a log file gets a line every tenth, not a redraw per run
    stream.flush()


def aggregate(summaries: list[dict], scenario: Scenario, step_s: float = 10.0) -> dict:
    """The batch statistics of issue 5 from the runs' summaries."""
    # The grid spans the search budget (a run that converged early holds its final estimate).
    horizon = max([scenario.budget.search_s] + [s["error_vs_time"][-1][0] for s in summaries if s["error_vs_time"]])
    grid = np.arange(0.0, horizon + step_s / 2, step_s)
    errors = np.empty((len(summaries), grid.size))
    for i, s in enumerate(summaries):
        evt = np.asarray(s["error_vs_time"], float)
        # Hold the last value past the end of a run: the final estimate stands.
        errors[i] = np.interp(grid, evt[:, 0], evt[:, 1], right=evt[-1, 1])
    final = np.array([s["devices"][0]["error_m"] if s["devices"][0]["error_m"] is not None else np.nan
                      for s in summaries])

    def at(t_s: float, stat) -> float | None:
        k = int(round(t_s / step_s))
        return float(stat(errors[:, k])) if k < grid.size else None

    return {
        "scenario": scenario.name,
        "runs": len(summaries),
        "seeds": [s["seed"] for s in summaries],
        "t_s": grid.tolist(),
        "mean_error_m": errors.mean(axis=0).round(2).tolist(),
        "std_error_m": errors.std(axis=0).round(2).tolist(),
        "median_error_m": np.median(errors, axis=0).round(2).tolist(),
        "median_error_5min_m": at(300.0, np.median),
        "mean_error_5min_m": at(300.0, np.mean),
        "mean_error_15min_m": at(900.0, np.mean),
        "median_final_error_m": float(np.nanmedian(final)),
        "mean_final_error_m": float(np.nanmean(final)),
        "p90_final_error_m": float(np.nanpercentile(final, 90)),
        "converged_fraction": float(np.mean([s["terminated"] == "converged" for s in summaries])),
        "terminated": {k: sum(s["terminated"] == k for s in summaries)
                       for k in sorted({s["terminated"] for s in summaries})},
        "reserve_violations": int(sum(not s["energy"]["reserve_kept"] for s in summaries)),
        "mean_time_to_fix_s": _mean_or_none([s["devices"][0]["time_to_fix_s"] for s in summaries]),
        "mean_frames": float(np.mean([s["devices"][0]["n_frames"] for s in summaries])),
        "sim_time_s": float(sum(s["sim_time_s"] for s in summaries)),
    }


def _mean_or_none(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def _write_batch(summaries: list[dict], scenario: Scenario, out_dir: Path, started: float, jobs: int,
                 interrupted: bool = False) -> dict:
    batch = aggregate(summaries, scenario)
    batch["wall_time_s"] = round(time.monotonic() - started, 2)
    batch["jobs"] = jobs
    if interrupted:
        batch["interrupted"] = True  # `runs` says how many of the asked-for seeds finished
    (out_dir / "batch.json").write_text(json.dumps(batch, indent=1) + "\n")
    return batch


def run_batch(scenario_path: str, out_dir: Path, runs: int, jobs: int, overrides: tuple[str, ...] = (),
              seed0: int | None = None, full_logs: bool = False, progress: bool = True) -> dict:
    scenario = load_scenario(scenario_path, overrides)
    seed0 = scenario.seed if seed0 is None else seed0
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    work = [_Job(str(scenario_path), tuple(overrides), seed0 + i, str(out_dir / f"run_{seed0 + i:05d}"), full_logs)
            for i in range(runs)]
    started = time.monotonic()
    summaries = []
    # One BLAS thread per worker: the GP's small matrices gain nothing from more, and
    # jobs x threads would oversubscribe the cores. Spawned workers read this at import.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    # 'spawn' keeps each worker's JSBSim instance and generators independent of the parent.
    try:
        with mp.get_context("spawn").Pool(processes=max(1, jobs)) as pool:
            for summary in pool.imap(_run_one, work, chunksize=1):
                summaries.append(summary)
                if progress:
                    _progress(len(summaries), runs, started)
    except KeyboardInterrupt:
        # An hour of runs is not thrown away: the runs finished so far are aggregated.
        if summaries:
            _write_batch(summaries, scenario, out_dir, started, jobs, interrupted=True)
        raise
    batch = _write_batch(summaries, scenario, out_dir, started, jobs)
    from cosim.report import plot_batch

    plot_batch(batch, [Path(j.out_dir) for j in work], out_dir)
    return batch
