"""The planner-configuration study of issue 5 (docs/benchmarks.md, "Every configuration
tried"): closed-loop missions over seeds with planner fields changed that are not YAML
keys (EI's xi, the wait timeout, the prior, local candidates), then `cosim batch`'s
statistics of them. Prints JSON (cosim.app.batch.aggregate).

    PYTHONPATH=. python tools/study.py SCENARIO.yaml --seeds 1000:1040 --tag NAME \\
        [--extra '{"k_stable": 10, "silence_dbm": -90.0, "ei_xi_db": 0.5}'] [--set KEY=VALUE ...] [--jobs 2]

`--extra` is a JSON object of PlannerParams fields applied with dataclasses.replace on
top of the scenario's planner; `--set` overrides scenario keys as in `cosim run`. The
scenarios the study was run on besides the shipped ones are in tools/study_scenarios/
(unseen-a, -b, -c). Each worker is a spawned process (one BLAS thread), so that the patched
planner_params lives in that worker only.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import sys
import tempfile
from pathlib import Path

from cosim.errors import UserError


def _parse_seeds(text: str) -> range:
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise UserError(f"--seeds {text!r}: expected FIRST:END (END excluded), e.g. 1000:1040") from None
    if b <= a:
        raise UserError(f"--seeds {text!r}: END must be above FIRST")
    return range(a, b)


def _run(job) -> dict:
    path, overrides, extra, seed, out = job
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import cosim.cosim as cc
    from cosim.scenario import load_scenario

    base = cc.planner_params
    if extra:
        cc.planner_params = lambda scenario: dataclasses.replace(base(scenario), **extra)
    return cc.run_mission(load_scenario(path, list(overrides)).with_seed(seed), Path(out) / f"seed-{seed}",
                          full_logs=False, plots=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--seeds", default="1:41", help="FIRST:END, END excluded (default 1:41)")
    ap.add_argument("--tag", default="study", help="a name for the configuration, printed back")
    ap.add_argument("--extra", default="{}", help="JSON object of PlannerParams fields")
    ap.add_argument("--set", action="append", default=[], help="scenario override KEY=VALUE (repeatable)")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    try:
        from cosim.app.batch import aggregate
        from cosim.onboard.locate.planner import PlannerParams
        from cosim.scenario import load_scenario

        seeds = _parse_seeds(args.seeds)
        try:
            extra = json.loads(args.extra)
        except json.JSONDecodeError as exc:
            raise UserError(f"--extra: not JSON ({exc.msg} at column {exc.colno})") from None
        if not isinstance(extra, dict):
            raise UserError("--extra: expected a JSON object of PlannerParams fields")
        fields = {f.name for f in dataclasses.fields(PlannerParams)}
        unknown = sorted(set(extra) - fields)
        if unknown:
            raise UserError(f"--extra: not PlannerParams fields: {', '.join(unknown)}")
        scenario = load_scenario(args.scenario, args.set)  # bad YAML or --set: the loader's message
    except UserError as exc:
        print(f"study: {exc}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="study_") as out:
        jobs = [(args.scenario, tuple(args.set), extra, s, out) for s in seeds]
        with mp.get_context("spawn").Pool(max(1, args.jobs)) as pool:
            summaries = pool.map(_run, jobs, chunksize=1)
    stats = aggregate(summaries, scenario)
    print(json.dumps({"tag": args.tag, "scenario": scenario.name, "seeds": [seeds.start, seeds.stop],
                      "extra": extra, "set": args.set, **stats}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
