"""`cosim compare`: the locating methods on the same seeds, a paired table and one figure.

Each method in --methods flies a Monte Carlo batch (`cosim.app.batch.run_batch`)
on the same seeds, seed0 .. seed0 + runs - 1, with `planner.method=<method>`
added to the user's --set overrides, into DIR/<method>/. The same seed draws the
same world (phone placement, probe times, channel), so the runs pair up: run k
of one method and run k of another differ only by the method.

The comparison is read back from the run folders' summary.json, matched by
seed (only seeds present for every method count). A run's error at time t is
the mean over its devices of each device's error_vs_time at t (the curve holds
its last value after the end of the search, as `batch.aggregate` does); its
final error is the mean over devices of error_m (a device never located counts
with its curve's last value, the error of the centre-of-area guess). Writes
compare.json, compare.md (one table) and compare.png (error vs time).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from cosim.errors import UserError
from cosim.scenario import METHODS, load_scenario

TIMES_S = (300, 600, 900)
STEP_S = 10.0


# ----------------------------------------------------------------- command
def add_arguments(p) -> None:
    p.add_argument("scenario", help="scenario YAML file (see scenarios/)")
    p.add_argument("--methods", default=",".join(METHODS),
                   help=f"comma list of planner.method values, the first the reference "
                        f"(default {','.join(METHODS)})")
    p.add_argument("--runs", type=int, default=100, help="number of seeds, the same for every method (default 100)")
    from cosim.app.commands import engine_arguments

    engine_arguments(p)  # --jobs, --scheduler: as cosim batch
    p.add_argument("--seed0", type=int, default=None, help="first seed (default: the scenario's)")
    p.add_argument("--out", help="comparison folder, one subfolder per method (default runs/NAME-compare)")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scenario value for every method, e.g. --set wind.speed_mps=8 (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def parse_methods(text: str) -> list[str]:
    """'paper,bayes' -> ['paper', 'bayes']; a UserError naming --methods for anything else."""
    names = [m.strip() for m in text.split(",")]
    names = [m for m in names if m]
    if not names:
        raise UserError(f"--methods {text!r}: name at least one method ({', '.join(METHODS)})")
    for m in names:
        if m not in METHODS:
            raise UserError(f"--methods {text}: unknown method {m!r}; the methods are {', '.join(METHODS)}")
    twice = sorted({m for m in names if names.count(m) > 1})
    if twice:
        raise UserError(f"--methods {text}: {', '.join(twice)} named more than once")
    return names


def main(args) -> int:
    from cosim.app.batch import run_batch

    methods = parse_methods(args.methods)
    if args.runs < 1:
        raise UserError(f"--runs {args.runs}: must be >= 1")
    if args.jobs < 1:
        raise UserError(f"--jobs {args.jobs}: must be >= 1")
    if args.seed0 is not None and args.seed0 < 0:
        raise UserError(f"--seed0 {args.seed0}: must be >= 0")
    for item in args.set:
        if item.partition("=")[0].strip() == "planner.method":
            raise UserError(f"--set {item}: compare sets planner.method itself; choose the methods with --methods")
    scenario = load_scenario(args.scenario, args.set)  # a bad --set is reported before anything flies
    for m in methods:  # and so is one that only this method's settings reject
        load_scenario(args.scenario, [*args.set, f"planner.method={m}"])
    from cosim.app.commands import scheduler_address

    scheduler = scheduler_address(args)
    seed0 = scenario.seed if args.seed0 is None else args.seed0
    seeds = list(range(seed0, seed0 + args.runs))
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-compare"
    out.mkdir(parents=True, exist_ok=True)
    try:
        for m in methods:
            if not args.quiet:
                print(f"cosim compare: {m}, {args.runs} runs from seed {seed0} -> {out / m}", file=sys.stderr,
                      flush=True)
            run_batch(args.scenario, out / m, args.runs, args.jobs, (*args.set, f"planner.method={m}"), seed0,
                      progress=not args.quiet, scheduler=scheduler)
    except KeyboardInterrupt:
        # As `cosim batch`: the runs finished so far (on every method) are compared.
        try:
            write_compare(out, methods, seeds, args.set, interrupted=True)
        except UserError:
            pass
        raise
    table = write_compare(out, methods, seeds, args.set)
    for m in methods:
        line = {"method": m, "runs": table["runs"], **table["methods"][m]}
        if m in table["paired"]:
            line["paired"] = table["paired"][m]
        print(json.dumps(line))
    return 0


def read_summaries(method_dir: Path, seeds=None, overrides=None) -> list[dict]:
    """The summary.json of every run folder under method_dir, by seed: only `seeds` and only
    runs flown with exactly `overrides`, if given (a folder may hold runs of an older compare)."""
    wanted = None if seeds is None else set(seeds)
    out = []
    for path in sorted(Path(method_dir).glob("run_*/summary.json")):
        try:
            s = json.loads(path.read_text())
        except (OSError, ValueError):
            continue  # a run cut short while writing its summary
        if (wanted is None or s.get("seed") in wanted) and (overrides is None or s.get("overrides") == list(overrides)):
            out.append(s)
    return sorted(out, key=lambda s: s["seed"])


def write_compare(out: Path, methods: list[str], seeds=None, overrides=None, interrupted: bool = False) -> dict:
    """Read DIR/<method>/run_*/summary.json, write compare.json, compare.md, compare.png; return the table.

    With `overrides` (the user's --set), only runs flown with them plus planner.method=<method> count."""
    out = Path(out)
    by_method = {m: read_summaries(out / m, seeds, None if overrides is None else [*overrides, f"planner.method={m}"])
                 for m in methods}
    table = paired_table(by_method)
    if interrupted:
        table["interrupted"] = True
    (out / "compare.json").write_text(json.dumps(table, indent=1) + "\n")
    (out / "compare.md").write_text(markdown_table(table))
    plot_compare(table, error_curves(_paired(by_method)[0]), out / "compare.png")
    return table


# -------------------------------------------------------- the comparison
def _paired(summaries_by_method: dict[str, list[dict]]) -> tuple[dict[str, list[dict]], list[int]]:
    """Keep the seeds every method has, in seed order; one summary per seed and method."""
    if not summaries_by_method:
        raise UserError("no method to compare")
    by_seed = {m: {s["seed"]: s for s in ss} for m, ss in summaries_by_method.items()}
    seeds = sorted(set.intersection(*(set(d) for d in by_seed.values())))
    if not seeds:
        raise UserError("no seed has a finished run for every method: nothing to compare")
    return {m: [d[k] for k in seeds] for m, d in by_seed.items()}, seeds


def _device_curve(dev: dict, t) -> np.ndarray:
    evt = np.asarray(dev.get("error_vs_time") or [], float)
    if evt.size == 0:
        return np.full(np.shape(t), np.nan)
    # Hold the last value past the end of the search: the final estimate stands.
    return np.interp(t, evt[:, 0], evt[:, 1], right=evt[-1, 1])


def run_errors(summary: dict, t) -> np.ndarray:
    """Error of one run at the times t: the mean over its devices."""
    curves = np.array([_device_curve(d, np.asarray(t, float)) for d in summary["devices"]])
    with np.errstate(all="ignore"):
        return np.nanmean(curves, axis=0) if curves.size else np.full(np.shape(t), np.nan)


def run_final_error(summary: dict) -> float:
    """Final error of one run: the mean over devices of error_m (an unlocated device: its curve's last value)."""
    values = []
    for d in summary["devices"]:
        if d.get("error_m") is not None:
            values.append(float(d["error_m"]))
        elif d.get("error_vs_time"):
            values.append(float(d["error_vs_time"][-1][1]))
    return float(np.mean(values)) if values else math.nan


def error_curves(paired: dict[str, list[dict]], step_s: float = STEP_S) -> dict:
    """Per method on a common step_s grid: mean, median, 25 % and 75 % quantiles over runs."""
    ends = [d["error_vs_time"][-1][0] for ss in paired.values() for s in ss for d in s["devices"]
            if d.get("error_vs_time")]
    horizon = max(ends + [max(TIMES_S)])
    grid = np.arange(0.0, horizon + step_s / 2, step_s)
    out = {"t_s": grid.tolist(), "methods": {}}
    for m, ss in paired.items():
        e = np.array([run_errors(s, grid) for s in ss])
        with np.errstate(all="ignore"):
            out["methods"][m] = {"mean": np.nanmean(e, axis=0), "median": np.nanmedian(e, axis=0),
                                 "q25": np.nanpercentile(e, 25, axis=0), "q75": np.nanpercentile(e, 75, axis=0)}
    return out


def _stat(values, fn) -> float | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(fn(v)) if v.size else None


def _r(x, nd=2):
    return None if x is None else round(x, nd)


def paired_table(summaries_by_method: dict[str, list[dict]], times_s=TIMES_S) -> dict:
    """The paired comparison of the methods' runs (their summary.json contents).

    Runs pair by "seed"; a seed missing from any method is dropped. The first
    method is the reference of "paired": relative changes (new / reference - 1)
    of the mean and median error, and the number of runs with a smaller error
    at the last of times_s. Errors are per run the mean over its devices."""
    paired, seeds = _paired(summaries_by_method)
    keys = [str(int(t)) if float(t).is_integer() else str(t) for t in times_s] + ["final"]
    last_key = keys[-2] if len(keys) > 1 else None
    errors = {}  # method -> {key: per-run errors}
    methods = {}
    for m, ss in paired.items():
        at = np.array([run_errors(s, times_s) for s in ss]).reshape(len(ss), len(times_s))
        errors[m] = {k: at[:, i] for i, k in enumerate(keys[:-1])}
        errors[m]["final"] = np.array([run_final_error(s) for s in ss])
        devices = [d for s in ss for d in s["devices"]]
        regions = [d.get("in_region90") for d in devices]
        fixes = [d["time_to_fix_s"] for d in devices if d.get("time_to_fix_s") is not None]
        methods[m] = {
            "mean_error_m": {k: _r(_stat(errors[m][k], np.mean)) for k in keys},
            "median_error_m": {k: _r(_stat(errors[m][k], np.median)) for k in keys},
            "p90_error_m": {k: _r(_stat(errors[m][k], lambda v: np.percentile(v, 90))) for k in keys},
            "rmse_m": {k: _r(_stat(errors[m][k], lambda v: np.sqrt(np.mean(v * v)))) for k in keys},
            # The Cramer-Rao bound of the frames each device had heard by the end of its search.
            "mean_crb_rms_m": _r(_stat([d.get("crb_rms_m") if d.get("crb_rms_m") is not None else np.nan
                                        for d in devices], np.mean)),
            # Over every device of every run: one without a region holds no truth.
            "coverage90": (None if all(r is None for r in regions)
                           else round(sum(r is True for r in regions) / len(regions), 4)),
            "mean_frames": _r(_stat([d["n_frames"] for d in devices], np.mean)),
            "mean_time_to_fix_s": _r(_stat(fixes, np.mean)),
            "located_fraction": round(len(fixes) / len(devices), 4) if devices else None,
            "all_located_fraction": round(float(np.mean([all(d.get("time_to_fix_s") is not None for d in s["devices"])
                                                         for s in ss])), 4),
            "mean_energy_wh": _r(_stat([s["energy"]["used_wh"] for s in ss], np.mean), 4),
            "reserve_violations": int(sum(not s["energy"]["reserve_kept"] for s in ss)),
        }
    for m in methods:
        crb, rmse = methods[m]["mean_crb_rms_m"], methods[m]["rmse_m"].get(last_key)
        methods[m][f"rmse_{last_key}s_over_mean_crb"] = (None if not crb or rmse is None or last_key is None
                                                        else round(rmse / crb, 3))
    names = list(paired)
    ref = names[0]
    out_paired = {}
    for m in names[1:]:
        entry = {"against": ref}
        for stat, fn in (("mean_error_m", np.mean), ("median_error_m", np.median)):
            change = {}
            for k in keys:
                a, b = _stat(errors[ref][k], fn), _stat(errors[m][k], fn)
                change[k] = None if a is None or b is None or a == 0 else round(b / a - 1.0, 4)
            entry[stat] = change
        if last_key is not None:
            entry[f"better_at_{last_key}s"] = int(np.sum(errors[m][last_key] < errors[ref][last_key]))
            entry[f"worse_at_{last_key}s"] = int(np.sum(errors[m][last_key] > errors[ref][last_key]))
        out_paired[m] = entry
    first = paired[ref][0]
    return {
        "scenario": first.get("scenario"),
        "runs": len(seeds),
        "seeds": seeds,
        "times_s": list(times_s),
        "error": "per run, the mean over its devices",
        "methods": methods,
        "paired": out_paired,
    }


# ---------------------------------------------------------------- outputs
def _minutes(key: str) -> str:
    return "final" if key == "final" else f"{float(key) / 60:g} min"


def _seeds_text(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return str(seeds[0]) if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
    if len(seeds) <= 8:
        return ", ".join(map(str, seeds))
    return f"{', '.join(map(str, seeds[:6]))}, ... ({len(seeds)} seeds)"


def _num(x, fmt="{:.0f}") -> str:
    return "-" if x is None else fmt.format(x)


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:+.0f} %"


def _share(x) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def markdown_table(table: dict) -> str:
    """compare.md: a caption line, then one row per method and one per paired change."""
    keys = list(table["methods"][next(iter(table["methods"]))]["mean_error_m"])
    ref = next(iter(table["methods"]))
    caption = (f"{table['scenario']}, seeds {_seeds_text(table['seeds'])} ({table['runs']} paired runs per method): "
               f"error (m) as mean / median / p90 over runs, each run's error the mean over its devices; "
               f"the paired row is the relative change of mean / median against {ref}"
               + (" (interrupted: the runs finished on every method)" if table.get("interrupted") else "") + ".")
    better_key = next((k for p in table["paired"].values() for k in p if k.startswith("better_at_")), None)
    head = (["method"] + [f"error {_minutes(k)}" for k in keys]
            + ["coverage 90 %", "frames / device", "time to fix (s)", "located", "runs all located", "energy (Wh)",
               "reserve violations"]
            + ([f"better at {_minutes(better_key[len('better_at_'):-1])} (runs)"] if better_key else []))
    rows = []
    for m, s in table["methods"].items():
        rows.append([m] + [" / ".join(_num(s[stat][k]) for stat in ("mean_error_m", "median_error_m", "p90_error_m"))
                           for k in keys]
                    + [_share(s["coverage90"]), _num(s["mean_frames"], "{:.1f}"),
                       _num(s["mean_time_to_fix_s"]), _share(s["located_fraction"]), _share(s["all_located_fraction"]),
                       _num(s["mean_energy_wh"], "{:.2f}"), str(s["reserve_violations"])]
                    + ([""] if better_key else []))
    for m, p in table["paired"].items():
        rows.append([f"{m} vs {p['against']}"]
                    + [f"{_pct(p['mean_error_m'][k])} / {_pct(p['median_error_m'][k])}" for k in keys]
                    + [""] * 7 + ([f"{p[better_key]} of {table['runs']}"] if better_key else []))
    lines = [caption, "", "| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def plot_compare(table: dict, curves: dict, path: Path) -> Path:
    """compare.png: per method the mean error vs time, its 25-75 % band and the median (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(curves["t_s"], float) / 60.0
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for i, (m, c) in enumerate(curves["methods"].items()):
        color = plt.cm.tab10(i)
        ax.fill_between(t, c["q25"], c["q75"], color=color, alpha=0.2, lw=0, label=f"{m}: 25-75 % quantiles")
        ax.plot(t, c["mean"], "-", color=color, label=f"{m}: mean")
        ax.plot(t, c["median"], "--", color=color, label=f"{m}: median")
    for ts in table.get("times_s", ()):
        ax.axvline(ts / 60.0, color="0.8", lw=0.7)
    ax.set_xlabel("time (min)")
    ax.set_ylabel("localisation error (m)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"{table['scenario']}: {table['runs']} paired runs, seeds {_seeds_text(table['seeds'])}\n"
                 f"error of each run = mean over its devices", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
