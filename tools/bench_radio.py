#!/usr/bin/env python3
"""Radio benchmarks, printed as JSON.

    python tools/bench_radio.py [--repeat 5]

- sim_15min_5dev_ms: the frames of a 15-minute flight with 5 devices (Android,
  iOS and paper schedules, realistic channel): SimulatedSniffer.frames(0, 900)
  after construction (best of --repeat fresh builds). Target <= 50 ms.
  Also polled in 18,000 windows of 50 ms, as the co-simulation asks.
- read_100k_pcap_s: reading 100,000 probe requests from a radiotap pcap (FCS
  verified) into Frames (best of --repeat). Target <= 1 s. Also pcapng.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.frames import Frame  # noqa: E402
from cosim.onboard.radio.sniffer import read_capture  # noqa: E402
from cosim.sim.radio.emitters import EmitterSpec, build_emitters  # noqa: E402
from cosim.sim.radio.pcap_writer import write_pcap, write_pcapng  # noqa: E402
from cosim.sim.radio.channel import ChannelParams, LogDistanceChannel  # noqa: E402
from cosim.sim.radio.sniffer_sim import SimulatedSniffer  # noqa: E402
from cosim.sim.radio.survey import Lawnmower  # noqa: E402


def bench_sim(seed: int) -> tuple[float, float, int]:
    t0 = time.perf_counter()
    models = ("android", "ios", "paper", "android", "ios")
    specs = [EmitterSpec(mac=f"02:00:00:00:00:{i:02x}", eirp_dbm=15.0, probe_model=m, dt_s=10.0, eps_s=5.0) for i, m in enumerate(models)]
    rng = np.random.default_rng(seed)
    ems = build_emitters(specs, rng, (1000.0, 1000.0))
    sn = SimulatedSniffer(ems, LogDistanceChannel(ChannelParams(), (1000.0, 1000.0), len(ems), rng))
    track = Lawnmower(1000.0, 1000.0, 80.0, 100.0, 15.8)
    t1 = time.perf_counter()
    frames = sn.frames(0.0, 900.0, track)
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, len(frames)


def bench_polled(seed: int, rate_hz: float = 20.0) -> tuple[float, int]:
    """The same flight heard in windows of 1/rate_hz s, as the co-simulation polls it."""
    models = ("android", "ios", "paper", "android", "ios")
    specs = [EmitterSpec(mac=f"02:00:00:00:00:{i:02x}", eirp_dbm=15.0, probe_model=m, dt_s=10.0, eps_s=5.0) for i, m in enumerate(models)]
    rng = np.random.default_rng(seed)
    ems = build_emitters(specs, rng, (1000.0, 1000.0))
    sn = SimulatedSniffer(ems, LogDistanceChannel(ChannelParams(), (1000.0, 1000.0), len(ems), rng))
    track = Lawnmower(1000.0, 1000.0, 80.0, 100.0, 15.8)
    n_win = int(900 * rate_hz)
    t0 = time.perf_counter()
    n = sum(len(sn.frames(k / rate_hz, (k + 1) / rate_hz, track)) for k in range(n_win))
    return time.perf_counter() - t0, n


def bench_read(path: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    r = read_capture(path)
    dt = time.perf_counter() - t0
    assert r.error is None
    return dt, len(r.frames)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args(argv)
    sims = [bench_sim(s) for s in range(args.repeat)]
    polled = [bench_polled(s) for s in range(args.repeat)]
    rng = np.random.default_rng(0)
    macs = [f"02:00:00:00:{i // 256:02x}:{i % 256:02x}" for i in range(50)]
    n = 100_000
    t = np.cumsum(rng.uniform(0.001, 0.02, n)).round(6)
    frames = [Frame(float(t[i]), macs[i % 50], int(rng.integers(-90, -20)), i % 4096, 6) for i in range(n)]
    out = {"machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}"}
    with tempfile.TemporaryDirectory() as tmp:
        pcap = Path(tmp) / "100k.pcap"
        pcapng = Path(tmp) / "100k.pcapng"
        write_pcap(pcap, frames)
        write_pcapng(pcapng, frames)
        reads = [bench_read(pcap) for _ in range(args.repeat)]
        reads_ng = [bench_read(pcapng) for _ in range(args.repeat)]
    out.update({
        "sim_15min_5dev_ms": round(1e3 * min(s[1] for s in sims), 2),
        "sim_15min_5dev_build_ms": round(1e3 * min(s[0] for s in sims), 2),
        "sim_15min_5dev_frames": sims[0][2],
        "sim_target_ms": 50,
        "sim_15min_5dev_polled_20hz_ms": round(1e3 * min(p[0] for p in polled), 2),
        "read_100k_pcap_s": round(min(r[0] for r in reads), 3),
        "read_100k_pcapng_s": round(min(r[0] for r in reads_ng), 3),
        "read_frames": reads[0][1],
        "read_target_s": 1.0,
        "repeat": args.repeat,
    })
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
