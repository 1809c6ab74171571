#!/usr/bin/env python3
"""Association benchmark, printed as JSON: speed, and memory over a 2-hour capture.

    python tools/bench_associate.py [--phones 200] [--hours 2] [--repeat 3]

A crowd of randomising phones (the five models of cosim/sim/radio/phones.py, a
fresh address at every probe, one probe every 4-12 s each) for --hours: every
frame a new random address, so every frame goes the slow way (a fingerprint
look-up and the candidates' rules), the worst case for association.

- frames_per_s: Associator.assign over the whole capture, drone positions
  given (best of --repeat; wall clock, and per CPU second: the machine is
  shared). Goal >= 100 000 frames/s.
- read_frames_per_s: the same frames read from a radiotap pcap by the onboard
  reader (elements parsed), for scale.
- memory: tracemalloc's current size after each quarter of the capture and the
  peak, with the addresses and devices remembered: bounded means it levels off
  (random addresses are forgotten after address_ttl_s, devices capped).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.frames import Frame  # noqa: E402
from cosim.onboard.radio.associate import Associator, grouping_scores  # noqa: E402
from cosim.onboard.radio.sniffer import read_capture  # noqa: E402
from cosim.sim.radio.emitters import Emitter, EmitterSpec  # noqa: E402
from cosim.sim.radio.pcap_writer import write_pcap  # noqa: E402
from cosim.sim.radio.phones import MODELS  # noqa: E402


def crowd(n_phones: int, hours: float, seed: int = 1):
    """(frames, true phone of each, drone positions) in time order."""
    names = list(MODELS)
    rng = np.random.default_rng(seed)
    rows = []
    for i, g in enumerate(rng.spawn(n_phones)):
        dt = float(rng.uniform(4.0, 12.0))
        spec = EmitterSpec(mac=f"3c:28:6d:00:{i // 256:02x}:{i % 256:02x}", probe_model="paper", dt_s=dt,
                           eps_s=dt / 2, mac_randomisation=True, phone=names[i % len(names)])
        em = Emitter(spec, g, (1000.0, 1000.0))
        tx = em.transmissions(0.0, hours * 3600.0)
        t = np.rint(tx.t_s * 1e6) / 1e6
        rssi = rng.integers(-90, -40, t.size)
        rows += [(tt, i, Frame(tt, m, int(r), int(q), 6, em.phone.ies[k]))
                 for tt, m, r, q, k in zip(t.tolist(), tx.mac.tolist(), rssi.tolist(), tx.seq.tolist(),
                                           tx.ies_idx.tolist())]
    rows.sort(key=lambda r: (r[0], r[1]))
    frames = [r[2] for r in rows]
    truth = [r[1] for r in rows]
    # the drone on a lawnmower at 15.8 m/s, 80 m up
    tt = np.array([f.t_s for f in frames])
    s = (tt * 15.8) % 4000.0
    pos = [(float(x), float(y), 80.0) for x, y in zip(np.abs((s % 2000.0) - 1000.0), (s // 100.0) % 1000.0)]
    return frames, truth, pos


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--phones", type=int, default=200)
    p.add_argument("--hours", type=float, default=2.0)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    frames, truth, pos = crowd(args.phones, args.hours)
    n = len(frames)
    best, best_cpu = float("inf"), float("inf")
    for _ in range(args.repeat):
        a = Associator()
        assign = a.assign
        t0, c0 = time.perf_counter(), time.process_time()
        found = [assign(f, x) for f, x in zip(frames, pos)]
        best, best_cpu = min(best, time.perf_counter() - t0), min(best_cpu, time.process_time() - c0)
    g = grouping_scores(truth, found)

    tracemalloc.start()
    a = Associator()
    base = tracemalloc.get_traced_memory()[0]
    quarters = []
    for k, (f, x) in enumerate(zip(frames, pos), 1):
        a.assign(f, x)
        if k % (n // 4) == 0 and len(quarters) < 4:
            quarters.append({"frames": k, "t_s": round(f.t_s, 1), "current_kib": round((tracemalloc.get_traced_memory()[0] - base) / 1024, 1),
                             "addresses": a.addresses_remembered, "devices": len(a.devices)})
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "crowd.pcap"
        write_pcap(path, frames)
        t0 = time.perf_counter()
        r = read_capture(path)
        read_s = time.perf_counter() - t0
        assert r.error is None and len(r.frames) == n

    print(json.dumps({
        "machine": platform.machine(), "python": platform.python_version(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "phones": args.phones, "hours": args.hours, "frames": n, "addresses": len({f.mac for f in frames}),
        "frames_per_s": round(n / best), "assign_us": round(1e6 * best / n, 2),
        "frames_per_cpu_s": round(n / best_cpu),  # the shared machine's load taken out
        "read_frames_per_s": round(n / read_s),
        "memory": {"quarters": quarters, "peak_kib": round(peak / 1024, 1)},
        "grouping": {"devices_found": g["groups"], "precision": round(g["precision"], 4), "recall": round(g["recall"], 4),
                     "note": "phones of one model restarting their counters mix without positions that tell them apart"},
    }, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
