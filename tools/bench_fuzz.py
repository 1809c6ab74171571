"""Fuzz benchmark: many generated hostile inputs into every parser and endpoint that takes outside bytes.

    python tools/bench_fuzz.py                       # 100 000 inputs per target
    python tools/bench_fuzz.py --count 20000 --max-seconds 120 --targets vehicle_endpoint,pcap

The targets and the input builders are `tests/fuzz_targets.py` (the same as the property-based
tests, which run a few thousand in the normal suite). The inputs here come from a seeded numpy
generator, so a run is repeatable: for each target a mix of

- structured MAVLink: valid packets (right length and CRC) of the messages the target handles,
  each field drawn from the values that break code (NaN, inf, integer extremes) or at random;
  several per datagram, now and then cut short or with a byte flipped;
- raw random datagrams (0..600 bytes);
- for the file targets: a valid seed file (scenario YAML, pcap fixtures, a survey CSV) mutated
  line- or byte-wise, or random bytes.

Prints JSON: per target the inputs fed, tracebacks (an exception other than the target's
documented refusal: must be 0; the first few are shown), hangs (one input taking longer than
--hang-seconds: must be 0), refusals, wall seconds, and the peak traced memory (tracemalloc)
of the target's state after the run, next to the process's max RSS.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import time
import traceback
import tracemalloc
from pathlib import Path

import logging

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests import fuzz_targets as fz  # noqa: E402


def _float(rng):
    if rng.random() < 0.6:
        return fz.SPECIAL_FLOATS[rng.integers(len(fz.SPECIAL_FLOATS))]
    return float(rng.normal(0.0, 10.0 ** rng.integers(0, 12)))


def _int(rng, lo, hi):
    r = rng.random()
    if r < 0.3 and lo <= 0 and hi >= 520:
        return int(fz.MEANINGFUL_INTS[rng.integers(len(fz.MEANINGFUL_INTS))])
    r = rng.random()
    if r < 0.3:
        return (lo, hi, 0, 1)[rng.integers(4)] if lo <= 0 else (lo, hi, 1)[rng.integers(3)]
    if r < 0.6:
        return int(rng.integers(0, min(hi, 300) + 1))   # small values: modes, ids, seqs
    return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if hi > 2**63 else np.int64))


def mavlink_input(rng, messages) -> bytes:
    out = b""
    for _ in range(int(rng.integers(1, 4))):
        msgid = int(messages[rng.integers(len(messages))])
        values = fz.values_from(fz.wire_fields(msgid), lambda: _float(rng), lambda lo, hi: _int(rng, lo, hi),
                                lambda n: rng.bytes(n))
        src = (1, 1) if rng.random() < 0.5 else (int(rng.integers(256)), int(rng.integers(256)))
        signature = rng.bytes(13) if rng.random() < 0.3 else None   # a forger's guess at a signature
        pkt = fz.mavlink_packet(msgid, values, src, seq=int(rng.integers(256)), signature=signature)
        r = rng.random()
        if r < 0.05:
            pkt = pkt[:int(rng.integers(len(pkt)))]
        elif r < 0.1:
            b = bytearray(pkt)
            b[rng.integers(len(b))] = int(rng.integers(256))
            pkt = bytes(b)
        out += pkt
    return out


def file_input(rng, seed) -> bytes:
    if isinstance(seed, list):
        seed = seed[rng.integers(len(seed))]
    r = rng.random()
    if r < 0.1:
        return rng.bytes(int(rng.integers(0, 2000)))
    n = int(rng.integers(1, 6))
    if seed[:1] in (b"#", b"n", b"d") or b"\n" in seed[:200]:   # a text seed: YAML or CSV
        picks = [(int(rng.integers(4)), int(rng.integers(10**6)), int(rng.integers(100))) for _ in range(n)]
        return fz.mutate_text(seed, picks)
    picks = [(int(rng.integers(4 * len(seed) + 40)), int(rng.integers(256))) for _ in range(n)]
    return fz.mutate_bytes(seed, picks)


def generate(name: str, rng, seeds):
    target = fz.TARGETS[name]
    if name in seeds:
        return file_input(rng, seeds[name])
    if target.messages and rng.random() < 0.85:
        return mavlink_input(rng, target.messages)
    if name == "ardupilot_json" and rng.random() < 0.7:   # right sizes, random content
        return rng.bytes((40, 72)[rng.integers(2)])
    return rng.bytes(int(rng.integers(0, 600)))


def run_target(name: str, count: int, max_s: float, hang_s: float, seed: int, seeds) -> dict:
    target = fz.TARGETS[name]
    rng = np.random.default_rng(seed)
    tracemalloc.start()
    state = target.make()
    t0 = time.perf_counter()
    fed = tracebacks = hangs = refusals = 0
    shown = []
    slowest = 0.0
    while fed < count and time.perf_counter() - t0 < max_s:
        data = generate(name, rng, seeds)
        t1 = time.perf_counter()
        try:
            target.feed(state, data)
        except Exception as exc:  # a refusal of the documented type is fine; anything else is a bug
            if target.refusal is not None and isinstance(exc, target.refusal):
                refusals += 1
            else:
                tracebacks += 1
                if len(shown) < 3:
                    shown.append({"input_hex": data[:120].hex(), "error": "".join(
                        traceback.format_exception_only(type(exc), exc)).strip(),
                        "where": traceback.extract_tb(exc.__traceback__)[-1].name})
        dt = time.perf_counter() - t1
        slowest = max(slowest, dt)
        hangs += dt > hang_s
        fed += 1
    wall = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {"inputs": fed, "tracebacks": tracebacks, "hangs": hangs, "refusals": refusals,
            "slowest_input_ms": round(slowest * 1e3, 2), "wall_s": round(wall, 1),
            "inputs_per_s": round(fed / wall) if wall > 0 else None,
            "peak_traced_mib": round(peak / 2**20, 2), "first_tracebacks": shown}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=100_000, help="inputs per target (default 100 000)")
    ap.add_argument("--max-seconds", type=float, default=600.0, help="time box per target (default 600)")
    ap.add_argument("--hang-seconds", type=float, default=2.0, help="one input slower than this is a hang")
    ap.add_argument("--targets", default=",".join(fz.TARGETS), help="comma-separated (default: all)")
    ap.add_argument("--seed", type=int, default=13)
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)   # the bridges log each bad packet they refuse: millions here
    seeds = fz.seed_texts()
    results = {}
    for i, name in enumerate(args.targets.split(",")):
        results[name] = run_target(name, args.count, args.max_seconds, args.hang_seconds, args.seed + i, seeds)
        print(f"{name}: {results[name]['inputs']} inputs, {results[name]['tracebacks']} tracebacks",
              file=sys.stderr)
    out = {"command": " ".join(["python", "tools/bench_fuzz.py", *(argv if argv is not None else sys.argv[1:])]),
           "machine": f"{platform.machine()} {platform.processor() or ''} python {platform.python_version()}".strip(),
           "targets": results,
           "total_tracebacks": sum(r["tracebacks"] for r in results.values()),
           "total_hangs": sum(r["hangs"] for r in results.values()),
           "max_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
    print(json.dumps(out, indent=1))
    return 0 if out["total_tracebacks"] == 0 and out["total_hangs"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
