"""Benchmark the HIL bridges at 400 Hz lock-step: our overhead per frame, with and without JSBSim.

    python tools/bench_bridges.py [--frames 8000]

Prints JSON. For each bridge:
  world_us     - stepping the world per frame (JSBSim run() at 120 Hz = 0.3 steps per 400 Hz frame,
                 plus the AirframeState built after each step, plus the battery)
  overhead_us  - everything else the bridge does per frame: decode the servo packet / MAVLink,
                 map the actuators, sensor models (PX4), encode JSON / MAVLink, socket send
  total_us     - the two together
measured in-process by the bridge's own counters (time.perf_counter_ns around its work; the
wait for the autopilot is excluded). `inproc` drives the bridge's frame handler directly;
`socket` runs the real UDP / TCP path on 127.0.0.1 with the autopilot's side played by a
peer in its own process (socket send included in overhead; the wait for the peer is not);
cpu_us_total is this process's CPU time per frame over the run (world + overhead, user +
kernel), which other load on a shared machine cannot inflate; it includes the busy
poll. The socket paths run with the bridges' default busy poll (DEFAULT_BUSY_POLL_US:
the bridge polls for the answer that long before it sleeps) and again with polling off
(`*_no_poll`), so the trade is visible.
Goal: overhead <= 100 us per frame.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import struct
import sys
import time
import multiprocessing
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import common  # noqa: E402

from cosim.bridges.ardupilot_json import ArduPilotJsonBridge, encode_servo_packet  # noqa: E402
from cosim.bridges.links import DEFAULT_BUSY_POLL_US, TcpServerLink  # noqa: E402
from cosim.bridges.mapping import default_mapping  # noqa: E402
from cosim.bridges.px4_hil import Px4HilBridge  # noqa: E402
from cosim.bridges.sensors import SensorConfig, SensorSuite  # noqa: E402
from cosim.bridges.world import world_from_scenario  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper-single.yaml"
RATE = 400


def _per_frame(stats) -> dict:
    n = max(stats.frames, 1)
    world = stats.world_ns / n / 1e3
    total = stats.total_ns / n / 1e3
    return {"frames": stats.frames, "world_us": round(world, 2), "overhead_us": round(total - world, 2),
            "total_us": round(total, 2)}


def _world():
    return world_from_scenario(load_scenario(SCENARIO), airborne=True)


def bench_ardupilot_inproc(frames: int) -> dict:
    world = _world()
    with ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0) as b:
        pwm = [1500, 1500, 1600] + [1500] * 13
        packets = [encode_servo_packet(RATE, k, pwm) for k in range(frames)]
        for p in packets:
            b.handle(p)
        return _per_frame(b.stats)


def _udp_peer(port: int, frames: int) -> None:
    """ArduPilot's side, in its own process (no GIL shared with the bridge)."""
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(5.0)
    pwm = [1500, 1500, 1600] + [1500] * 13
    for k in range(frames):
        peer.sendto(struct.pack("<HHI16H", 18458, RATE, k, *pwm), ("127.0.0.1", port))
        peer.recvfrom(65536)
    peer.close()


def bench_ardupilot_udp(frames: int, busy_poll_us: float = DEFAULT_BUSY_POLL_US) -> dict:
    world = _world()
    b = ArduPilotJsonBridge(world, default_mapping("ardupilot"), port=0, busy_poll_us=busy_poll_us)
    proc = multiprocessing.get_context("spawn").Process(target=_udp_peer, args=(b.port, frames))
    proc.start()
    cpu0 = time.process_time()
    b.serve(max_frames=frames, idle_timeout_s=20.0)
    cpu = time.process_time() - cpu0
    proc.join(timeout=20.0)
    b.close()
    out = _per_frame(b.stats)
    out["cpu_us_total"] = round(cpu / max(b.stats.frames, 1) * 1e6, 2)
    return out


class _AnsweringLink:
    """An in-memory PX4: answers each frame with HIL_ACTUATOR_CONTROLS at the frame's time."""

    def __init__(self):
        self.mav = common.MAVLink(None, srcSystem=1, srcComponent=1)
        self.bridge = None
        self.controls = [0.05, 0.05, 0.6] + [0.0] * 13

    def describe(self):
        return "memory"

    def accept(self, timeout_s):
        return None

    def send(self, data):
        self._pending = data

    def recv(self, timeout_s):
        t_us = int(round(self.bridge.world.t_s * 1e6))
        return self.mav.hil_actuator_controls_encode(t_us, self.controls, 129, 1).pack(self.mav)

    def close(self):
        return None


def _px4_bridge(link, world, scenario):
    sensors = SensorSuite(scenario.area.origin, SensorConfig(), np.random.default_rng(0))
    return Px4HilBridge(world, default_mapping("px4"), sensors, link, rate_hz=RATE, ground_truth_hz=0.0)


def bench_px4_inproc(frames: int) -> dict:
    scenario = load_scenario(SCENARIO)
    world = world_from_scenario(scenario, airborne=True)
    link = _AnsweringLink()
    b = _px4_bridge(link, world, scenario)
    link.bridge = b
    b.serve(max_frames=frames)
    return _per_frame(b.stats)


def _tcp_peer(port: int, frames: int) -> None:
    """PX4's side, in its own process: answer each HIL_SENSOR with HIL_ACTUATOR_CONTROLS."""
    mav = common.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = common.MAVLink(None)
    s = socket.create_connection(("127.0.0.1", port), timeout=10.0)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    n = 0
    try:
        while n < frames:
            data = s.recv(65536)
            if not data:
                break
            for m in rx.parse_buffer(data) or ():
                if m.get_type() == "HIL_SENSOR":
                    n += 1
                    s.sendall(mav.hil_actuator_controls_encode(m.time_usec, [0.05, 0.05, 0.6] + [0.0] * 13,
                                                               129, 1).pack(mav))
    finally:
        s.close()


def bench_px4_tcp(frames: int, busy_poll_us: float = DEFAULT_BUSY_POLL_US) -> dict:
    scenario = load_scenario(SCENARIO)
    world = world_from_scenario(scenario, airborne=True)
    link = TcpServerLink("127.0.0.1", 0, busy_poll_us=busy_poll_us)
    b = _px4_bridge(link, world, scenario)
    proc = multiprocessing.get_context("spawn").Process(target=_tcp_peer, args=(link.port, frames))
    proc.start()
    cpu0 = time.process_time()
    b.serve(max_frames=frames, connect_timeout_s=20.0)
    cpu = time.process_time() - cpu0
    proc.join(timeout=20.0)
    link.close()
    out = _per_frame(b.stats)
    out["cpu_us_total"] = round(cpu / max(b.stats.frames, 1) * 1e6, 2)
    out["wait_us"] = round(b.stats.wait_ns / max(b.stats.frames, 1) / 1e3, 2)
    return out


def _best(fn, args, **kw) -> dict:
    runs = [fn(args.frames, **kw) for _ in range(args.repeats)]
    best = min(runs, key=lambda r: r["total_us"])
    best["median_overhead_us"] = float(np.median([r["overhead_us"] for r in runs]))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    result = {
        "machine": {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count(),
                    "loadavg_1min_at_start": round(load0, 2)},
        "rate_hz": RATE, "frames": args.frames, "repeats": args.repeats,
        "busy_poll_us": DEFAULT_BUSY_POLL_US,
        "ardupilot_json": {"inproc": _best(bench_ardupilot_inproc, args), "udp": _best(bench_ardupilot_udp, args),
                           "udp_no_poll": _best(bench_ardupilot_udp, args, busy_poll_us=0)},
        "px4_hil": {"inproc": _best(bench_px4_inproc, args), "tcp": _best(bench_px4_tcp, args),
                    "tcp_no_poll": _best(bench_px4_tcp, args, busy_poll_us=0)},
        "goal_overhead_us": 100,
        "note": "best of `repeats` runs (the machine is shared: other load only ever adds time); "
                "median_overhead_us is the median run",
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
