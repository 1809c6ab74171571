"""`cosim sweep`: a batch per cell of a grid of scenario values, on one engine.

    cosim sweep scenarios/paper-single.yaml --grid flight.alt_m=60,80,100 \\
        --grid flight.loiter_radius_m=50,80 --runs 200

Every cell flies the same seeds (seed0 .. seed0 + runs - 1): the cells are
paired, so a difference between two cells is the grid's doing, not the luck of
the draw. All the cells' runs go to the engine together (the embedded pool or
a Dask cluster, as `cosim batch`), each cell is a batch folder of its own
(`cell_NN/`, resumable with --resume), and the sweep writes `sweep.json`,
`sweep.csv` (one row per cell: mean and median error at 5, 10 and 15 min) and
`sweep.png` (the same as bars).
"""

from __future__ import annotations

import csv
import itertools
import json
import time
from pathlib import Path

from cosim.errors import UserError
from cosim.scenario import load_scenario

MARKS_S = (300.0, 600.0, 900.0)


def add_arguments(p) -> None:
    from cosim.app.commands import engine_arguments

    p.add_argument("scenario", help="scenario YAML file (see scenarios/)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY.PATH=V1,V2,...", required=True,
                   help="a scenario key (any --set key) and its values; repeat for more axes")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scenario value in every cell (repeatable)")
    p.add_argument("--runs", type=int, default=100, help="seeds per cell (default 100)")
    engine_arguments(p)
    p.add_argument("--seed0", type=int, default=None, help="first seed (default: the scenario's)")
    p.add_argument("--out", help="sweep folder (default runs/NAME-sweep)")
    p.add_argument("--resume", metavar="DIR", default=None, help="finish the sweep in DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def split_values(text: str) -> list[str]:
    """'60,80,[0, 1000]' -> ['60', '80', '[0, 1000]']: commas inside brackets belong to a value."""
    out, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    out.append(cur.strip())
    return out


def parse_grid(items: list[str], scenario_path: str, sets: tuple[str, ...]) -> dict[str, list[str]]:
    """{key: [values]} from the --grid options, each value checked against the scenario."""
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UserError(f"--grid {item!r}: expected KEY.PATH=V1,V2,... e.g. flight.alt_m=60,80,100")
        if key in grid:
            raise UserError(f"--grid {key}: given twice (put all its values in one --grid)")
        vals = split_values(values)
        if not all(vals):
            raise UserError(f"--grid {item!r}: an empty value (values are separated by commas)")
        if len(set(vals)) != len(vals):
            raise UserError(f"--grid {key}: a value is repeated in {values!r}")
        for v in vals:
            try:
                load_scenario(scenario_path, (*sets, f"{key}={v}"))
            except UserError as exc:
                raise UserError(f"--grid {key}={v}: {exc}") from None
        grid[key] = vals
    return grid


def cells_of(grid: dict[str, list[str]]) -> list[dict[str, str]]:
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]


def at(batch: dict, key: str, t_s: float) -> float:
    """batch[key] (a curve on batch['t_s']) at t_s; past the grid's end the final estimate stands."""
    t = batch["t_s"]
    k = min(int(round(t_s / (t[1] - t[0]))) if len(t) > 1 else 0, len(t) - 1)
    return batch[key][k]


def run_sweep(scenario_path: str, out_dir: Path, grid: dict[str, list[str]], runs: int, jobs: int,
              sets: tuple[str, ...] = (), seed0: int | None = None, scheduler: str | None = None,
              resume: bool = False, progress: bool = True) -> dict:
    from cosim.app.batch import Cell, run_cells
    from cosim.app.engines import make_engine

    scenario = load_scenario(scenario_path, sets)
    seed0 = scenario.seed if seed0 is None else seed0
    seeds = list(range(seed0, seed0 + runs))
    out_dir = Path(out_dir)
    combos = cells_of(grid)
    cells = []
    for i, values in enumerate(combos):
        overrides = (*sets, *(f"{k}={v}" for k, v in values.items()))
        try:
            cells.append(Cell(str(scenario_path), overrides, seeds, out_dir / f"cell_{i:02d}"))
        except UserError as exc:  # each value passed alone: this combination is what is wrong
            raise UserError(f"--grid cell {values}: {exc}") from None
    started = time.monotonic()
    engine = make_engine(scheduler, jobs)
    try:
        batches = run_cells(cells, engine, resume, progress)
    finally:
        engine.close()
    rows = []
    for i, (values, b) in enumerate(zip(combos, batches)):
        row = {"cell": f"cell_{i:02d}", **values, "runs": b["runs"]}
        for t_s in MARKS_S:
            m = int(t_s // 60)
            row[f"mean_error_{m}min_m"] = at(b, "mean_error_m", t_s)
            row[f"median_error_{m}min_m"] = at(b, "median_error_m", t_s)
        row["median_final_error_m"] = round(b["median_final_error_m"], 2)
        row["converged_fraction"] = b["converged_fraction"]
        row["retries"] = b["retries"]
        rows.append(row)
    sweep = {"scenario": scenario.name, "grid": grid, "set": list(sets), "runs": runs, "seeds": seeds,
             "cells": rows, "wall_time_s": round(time.monotonic() - started, 2), "jobs": engine.jobs,
             "retries": sum(b["retries"] for b in batches)}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "sweep.json").write_text(json.dumps(sweep, indent=1) + "\n")
    with open(out_dir / "sweep.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot_sweep(sweep, out_dir / "sweep.png")
    return sweep


def plot_sweep(sweep: dict, path: Path) -> Path:
    """Mean (bars) and median (dots) error at 5, 10 and 15 min, one group of bars per mark."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = sweep["cells"]
    keys = list(sweep["grid"])
    labels = [", ".join(f"{k.split('.')[-1]}={r[k]}" for k in keys) for r in rows]
    x = np.arange(len(MARKS_S))
    width = 0.8 / len(rows)
    fig, ax = plt.subplots(figsize=(max(6.4, 1.2 * len(rows) + 3), 4.0))
    for i, (row, label) in enumerate(zip(rows, labels)):
        color = plt.cm.tab10(i % 10)
        xs = x - 0.4 + width * (i + 0.5)
        means = [row[f"mean_error_{int(t // 60)}min_m"] for t in MARKS_S]
        medians = [row[f"median_error_{int(t // 60)}min_m"] for t in MARKS_S]
        ax.bar(xs, means, width * 0.9, color=color, alpha=0.75, label=label)
        ax.plot(xs, medians, "o", color="k", ms=3)
    ax.plot([], [], "o", color="k", ms=3, label="median")
    ax.set_xticks(x, [f"{int(t // 60)} min" for t in MARKS_S])
    ax.set_ylabel("localisation error (m): mean (bar), median (dot)")
    ax.set_title(f"{sweep['scenario']}: {sweep['runs']} paired seeds per cell")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(args) -> int:
    from cosim.app.commands import scheduler_address

    if args.runs < 1 or args.jobs < 1:
        raise UserError(f"--runs {args.runs} --jobs {args.jobs}: both must be >= 1")
    scenario = load_scenario(args.scenario, args.set)
    grid = parse_grid(args.grid, args.scenario, tuple(args.set))
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        raise UserError(f"--out {args.out} and --resume {args.resume}: a resumed sweep stays in its folder")
    out = Path(args.resume or args.out or Path("runs") / f"{scenario.name}-sweep")
    if args.resume and not out.is_dir():
        raise UserError(f"--resume {out}: no such folder")
    sweep = run_sweep(args.scenario, out, grid, args.runs, args.jobs, tuple(args.set), args.seed0,
                      scheduler_address(args), bool(args.resume), progress=not args.quiet)
    cols = ["cell", *grid, "mean_error_5min_m", "median_error_5min_m", "mean_error_10min_m", "median_error_10min_m",
            "mean_error_15min_m", "median_error_15min_m"]
    print(" | ".join(cols))
    for row in sweep["cells"]:
        print(" | ".join(str(row[c]) for c in cols))
    print(f"{len(sweep['cells'])} cells x {sweep['runs']} runs in {sweep['wall_time_s']:.0f} s -> {out}")
    return 0
