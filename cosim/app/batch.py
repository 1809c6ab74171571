"""Monte Carlo over seeds: many closed-loop missions on an engine (cosim/app/engines.py).

Each run is the same lock-step co-simulation `cosim run` performs, with the
scenario's seed replaced by seed0 + i. The batch aggregates the first device's
error against time on a 10 s grid (a run that has finished keeps its final
estimate, as the aircraft would report it), and writes `batch.json`, the
paper's error-bar figure and ten trajectories.

Nothing is lost when something dies: each finished run's summary is written,
atomically, to `summaries/run_NNNNN.json` in the batch folder as it arrives, and
`batch_spec.json` says which scenario, overrides and seeds the folder holds.
`--resume DIR` reads both, runs only the seeds without a summary, and
aggregates all of them in seed order, so an interrupted batch, once resumed,
gives the batch.json an uninterrupted one gives (apart from wall_time_s).

A sweep (cosim/app/sweep.py) is several such batches, one per cell of its grid,
sent to the engine together.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.errors import UserError
from cosim.scenario import Scenario, load_scenario, scenario_from_text

SUMMARIES_DIR = "summaries"
SPEC_FILE = "batch_spec.json"


@dataclass(frozen=True)
class RunJob:
    """One run, as sent to a worker: the scenario's text travels with it (a worker on another
    machine need not have the file)."""

    scenario_text: str
    scenario_path: str
    overrides: tuple[str, ...]
    seed: int
    out_dir: str
    full_logs: bool


def run_one(job: RunJob) -> dict:
    """A worker's task: fly the run, write its run folder there, return its summary."""
    from cosim.cosim import run_mission

    scenario = scenario_from_text(job.scenario_text, job.scenario_path, job.overrides).with_seed(job.seed)
    return run_mission(scenario, Path(job.out_dir), full_logs=job.full_logs, plots=False)


@dataclass
class Cell:
    """One batch: a scenario file with its overrides, flown for `seeds`, in `out_dir`."""

    scenario_path: str
    overrides: tuple[str, ...]
    seeds: list[int]
    out_dir: Path
    full_logs: bool = False
    text: str = field(init=False)
    scenario: Scenario = field(init=False)
    done: dict[int, dict] = field(init=False, default_factory=dict)
    retries: int = field(init=False, default=0)

    def __post_init__(self):
        self.scenario = load_scenario(self.scenario_path, self.overrides)  # a bad file or key fails here
        self.text = Path(self.scenario_path).read_text()
        self.out_dir = Path(self.out_dir)

    def spec(self) -> dict:
        return {"scenario": str(self.scenario_path), "scenario_sha256": hashlib.sha256(self.text.encode()).hexdigest(),
                "overrides": list(self.overrides), "seed0": self.seeds[0], "runs": len(self.seeds),
                "full_logs": self.full_logs}

    def run_dir(self, seed: int) -> Path:
        return self.out_dir / f"run_{seed:05d}"

    def summary_path(self, seed: int) -> Path:
        return self.out_dir / SUMMARIES_DIR / f"run_{seed:05d}.json"

    def pending(self) -> list[RunJob]:
        return [RunJob(self.text, str(self.scenario_path), tuple(self.overrides), s, str(self.run_dir(s)),
                       self.full_logs) for s in self.seeds if s not in self.done]

    def prepare(self, resume: bool) -> None:
        """A fresh batch: clear old summaries, write the spec. A resumed one: check the spec and
        take the summaries already there."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        spec_path = self.out_dir / SPEC_FILE
        summaries = self.out_dir / SUMMARIES_DIR
        if resume:
            self._check_spec(spec_path)
            for seed in self.seeds:
                try:
                    self.done[seed] = json.loads(self.summary_path(seed).read_text())
                except (OSError, ValueError):
                    continue  # not finished (a partial file cannot exist: they are renamed into place)
            self.retries = _earlier_retries(self.out_dir / "batch.json")
            return
        if summaries.is_dir():
            for old in summaries.glob("run_*.json"):
                old.unlink()  # another batch's runs must never be taken up by a later --resume
        _write_atomic(spec_path, json.dumps(self.spec(), indent=1) + "\n")

    def _check_spec(self, spec_path: Path) -> None:
        try:
            old = json.loads(spec_path.read_text())
        except FileNotFoundError:
            raise UserError(f"--resume {self.out_dir}: no {SPEC_FILE} there (not a batch folder, or a batch "
                            "from before resumable batches)") from None
        except ValueError as exc:
            raise UserError(f"--resume {self.out_dir}: {SPEC_FILE} is not valid JSON ({exc})") from None
        new = self.spec()
        for key in ("scenario_sha256", "overrides", "seed0", "full_logs"):
            if old.get(key) != new[key]:
                what = "the scenario file's content" if key == "scenario_sha256" else key
                raise UserError(f"--resume {self.out_dir}: {what} differs from the batch being resumed "
                                f"({old.get(key)!r} there, {new[key]!r} now)")

    def record(self, summary: dict) -> None:
        """A finished run: its summary into summaries/, atomically, before anything else."""
        _write_atomic(self.summary_path(summary["seed"]), json.dumps(summary, indent=1) + "\n")
        self.done[summary["seed"]] = summary

    def summaries(self) -> list[dict]:
        """The finished runs in seed order, each as read back from its JSON (the same whether it
        was flown now or in an earlier, interrupted session)."""
        return [json.loads(json.dumps(self.done[s])) for s in self.seeds if s in self.done]

    def write_batch(self, wall_s: float, jobs: int, interrupted: bool = False) -> dict:
        batch = aggregate(self.summaries(), self.scenario)
        batch["wall_time_s"] = round(wall_s, 2)
        batch["jobs"] = jobs
        batch["retries"] = self.retries  # runs given to another worker after theirs died
        if interrupted:
            batch["interrupted"] = True  # `runs` says how many of the asked-for seeds finished
        _write_atomic(self.out_dir / "batch.json", json.dumps(batch, indent=1) + "\n")
        return batch


def _write_atomic(path: Path, text: str) -> None:
    """Write-then-rename: a reader (or a resumed batch) sees the whole file or none of it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _earlier_retries(batch_json: Path) -> int:
    try:
        return int(json.loads(batch_json.read_text()).get("retries", 0))
    except (OSError, ValueError, TypeError):
        return 0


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


def run_cells(cells: list[Cell], engine, resume: bool = False, progress: bool = True) -> list[dict]:
    """Fly every cell's missing runs on `engine` (all cells at once: the workers stay busy across
    cells), record each as it finishes, and write each cell's batch.json; return those."""
    for cell in cells:
        cell.prepare(resume)
    started = time.monotonic()
    owner = {}
    work = []
    for cell in cells:
        for job in cell.pending():
            owner[job.out_dir] = cell
            work.append(job)
    total = sum(len(c.seeds) for c in cells)
    done = total - len(work)
    if resume and progress:
        print(f"resuming: {done} of {total} runs already done, {len(work)} to fly", file=sys.stderr)
    try:
        with contextlib.closing(engine.run(run_one, work)) as results:
            for job, summary in results:
                owner[job.out_dir].record(summary)
                done += 1
                if progress:
                    _progress(done, total, started)
    except BaseException:  # Ctrl-C, a lost scheduler, a run that raised
        # An hour of runs is not thrown away: they are in summaries/ and in an interim batch.json.
        _count_retries(engine, owner)
        for cell in cells:
            if cell.done:
                cell.write_batch(time.monotonic() - started, engine.jobs, interrupted=True)
        raise
    _count_retries(engine, owner)
    return [cell.write_batch(time.monotonic() - started, engine.jobs) for cell in cells]


def _count_retries(engine, owner: dict) -> None:
    for job, n in getattr(engine, "retried", ()):
        owner[job.out_dir].retries += n
    engine.retried = []


def run_batch(scenario_path: str, out_dir: Path, runs: int, jobs: int, overrides: tuple[str, ...] = (),
              seed0: int | None = None, full_logs: bool = False, progress: bool = True,
              scheduler: str | None = None, resume: bool = False) -> dict:
    """`cosim batch`: `runs` seeds from seed0 (default the scenario's) on the embedded pool of
    `jobs` processes, or on the Dask cluster at `scheduler` ("local": one started here)."""
    from cosim.app.engines import make_engine
    from cosim.report import plot_batch

    scenario = load_scenario(scenario_path, overrides)
    seed0 = scenario.seed if seed0 is None else seed0
    cell = Cell(str(scenario_path), tuple(overrides), list(range(seed0, seed0 + runs)), Path(out_dir), full_logs)
    engine = make_engine(scheduler, jobs)
    try:
        (batch,) = run_cells([cell], engine, resume, progress)
    finally:
        engine.close()
    plot_batch(batch, [cell.run_dir(s) for s in cell.seeds], cell.out_dir)
    return batch
