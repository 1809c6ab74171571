"""Randomisation on against off, and device against address identity: the paired closed-loop table.

Reads the run folders of `cosim batch` runs of one scenario on the same seeds (each
batch a condition, e.g. randomisation on / off via --set) and compares the target's
error (summary.json's headline error_vs_time: the scenario's `target` device) at
--at seconds, paired by seed. A run whose search ended earlier holds its last value
(as batch.aggregate does). Prints JSON, or markdown with --md.

    python tools/identity_compare.py off=runs/off on=runs/on-device on-mac=runs/on-mac [--at 900] [--md]

The first condition is the reference: each other one gets its mean's change against
it, with a paired bootstrap 95 % interval (2000 resamples of the seeds, seed 0).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def error_at(evt: list, t_s: float) -> float:
    """The error of an error_vs_time curve at t_s (its last value past its end)."""
    e = [v for t, v in evt if t <= t_s + 1e-9]
    return float(e[-1]) if e else float(evt[0][1])


def load(folder: Path, t_s: float) -> dict[int, dict]:
    out = {}
    for p in sorted(Path(folder).glob("run_*/summary.json")):
        s = json.loads(p.read_text())
        a = s.get("association", {})
        out[int(s["seed"])] = {"error_m": error_at(s["error_vs_time"], t_s), "precision": a.get("pairwise_precision"),
                               "recall": a.get("pairwise_recall"),
                               "mixed": a.get("mixed_groups"), "devices_found": a.get("devices_found"),
                               "addresses": a.get("addresses"), "frames": s["frames"]["kept"]}
    return out


def compare(conditions: dict[str, Path], t_s: float) -> dict:
    runs = {k: load(v, t_s) for k, v in conditions.items()}
    seeds = sorted(set.intersection(*(set(r) for r in runs.values())))
    if not seeds:
        raise SystemExit("no seed is present in every condition")
    ref = next(iter(runs))
    base = np.array([runs[ref][s]["error_m"] for s in seeds])
    rng = np.random.default_rng(0)
    boot = rng.integers(0, len(seeds), size=(2000, len(seeds)))
    out = {"t_s": t_s, "seeds": [seeds[0], seeds[-1]], "runs": len(seeds), "reference": ref, "conditions": {}}
    for k, r in runs.items():
        e = np.array([r[s]["error_m"] for s in seeds])
        row = {"mean_error_m": round(float(e.mean()), 1), "median_error_m": round(float(np.median(e)), 1),
               "under_100m": round(float(np.mean(e < 100.0)), 3)}
        prec = [r[s]["precision"] for s in seeds if r[s]["precision"] is not None]
        if prec:
            row.update({"min_pairwise_precision": round(min(prec), 4),
                        "mean_pairwise_recall": round(float(np.mean([r[s]["recall"] for s in seeds])), 4),
                        "runs_with_a_mixed_group": int(sum(r[s]["mixed"] > 0 for s in seeds)),
                        "mean_devices_found": round(float(np.mean([r[s]["devices_found"] for s in seeds])), 2),
                        "mean_addresses": round(float(np.mean([r[s]["addresses"] for s in seeds])), 1)})
        if k != ref:
            change = (e.mean() - base.mean()) / base.mean()
            ratios = e[boot].mean(axis=1) / base[boot].mean(axis=1) - 1.0
            row.update({"mean_change": round(float(change), 4),
                        "mean_change_95ci": [round(float(np.percentile(ratios, 2.5)), 4),
                                             round(float(np.percentile(ratios, 97.5)), 4)]})
        out["conditions"][k] = row
    return out


def markdown(res: dict) -> str:
    lines = [f"Paired, seeds {res['seeds'][0]}-{res['seeds'][1]} ({res['runs']} runs), target error at "
             f"{res['t_s']:g} s; reference {res['reference']}.", "",
             "| condition | mean error | median | < 100 m | mean vs reference (95 % CI) | devices found | "
             "addresses | min pairwise precision | mean pairwise recall | runs with a mixed group |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for k, r in res["conditions"].items():
        ch = "-" if "mean_change" not in r else (f"{100 * r['mean_change']:+.1f} % ({100 * r['mean_change_95ci'][0]:+.1f}"
                                                 f" .. {100 * r['mean_change_95ci'][1]:+.1f} %)")
        lines.append(f"| {k} | {r['mean_error_m']:.1f} m | {r['median_error_m']:.1f} m | {100 * r['under_100m']:.0f} % | "
                     f"{ch} | {r.get('mean_devices_found', '-')} | {r.get('mean_addresses', '-')} | "
                     f"{r.get('min_pairwise_precision', '-')} | {r.get('mean_pairwise_recall', '-')} | "
                     f"{r.get('runs_with_a_mixed_group', '-')} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("conditions", nargs="+", metavar="NAME=FOLDER")
    p.add_argument("--at", type=float, default=900.0, help="mission time of the comparison (s, default 900)")
    p.add_argument("--md", action="store_true")
    args = p.parse_args(argv)
    conds = {}
    for c in args.conditions:
        name, sep, folder = c.partition("=")
        if not sep or not Path(folder).is_dir():
            print(f"identity_compare: {c!r}: expected NAME=FOLDER of an existing batch folder", file=sys.stderr)
            return 2
        conds[name] = Path(folder)
    res = compare(conds, args.at)
    print(markdown(res) if args.md else json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
