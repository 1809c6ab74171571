"""The simulated sniffer, hurt: a stall (it delivers nothing) and garbage (frames no
radio can have heard: impossible RSSI, broken addresses, times out of order, NaN).

`FaultyFrames` wraps the co-simulation's frame source. Frames heard during a stall
are never delivered (counted: `stalled_frames`); garbage comes at `rate_hz`, mixed
with the real frames. `delivered` counts the real frames handed over - what the
onboard side must keep, every one, in packets.csv.
"""

from __future__ import annotations

import math

from cosim.frames import Frame
from cosim.sim.faults.log import FaultLog, Windows

SNIFFER_KINDS = ("sniffer_stall", "sniffer_garbage")


def garbage_frame(rng, t_s: float) -> Frame:
    """One frame of rubbish, of one of a few kinds a broken driver or capture gives."""
    k = int(rng.integers(6))
    mac = ":".join(f"{int(b):02x}" for b in rng.integers(0, 256, 6))
    if k == 0:
        return Frame(t_s, mac, int(rng.integers(1, 128)), int(rng.integers(4096)), 6)  # positive dBm: no
    if k == 1:
        return Frame(t_s, mac, int(rng.integers(-10_000, -200)), 0, 6)  # far below any receiver
    if k == 2:
        return Frame(math.nan, mac, -70, 0, 6)
    if k == 3:
        return Frame(t_s - 1e6, mac, -70, 0, 6)  # a time from long ago
    if k == 4:
        return Frame(t_s, "zz:" + mac[3:], -70, 0, 6)  # not an address
    return Frame(t_s + 1e6, mac, -70, 0, 6)  # a time from the future


class FaultyFrames:
    """A FrameSource with the scenario's sniffer faults."""

    def __init__(self, inner, faults, rng, log: FaultLog):
        self.inner = inner
        self._windows = Windows([f for f in faults if f.kind in SNIFFER_KINDS])
        self._rng = rng
        self._log = log
        self.delivered = 0
        self._t_garbage_s: float | None = None

    def frames_until(self, t_s: float) -> list[Frame]:
        frames = self.inner.frames_until(t_s)
        active = self._windows.active(t_s)
        if not active:
            self._t_garbage_s = None
            self.delivered += len(frames)
            return frames
        for f in active:
            if f.kind == "sniffer_stall":
                self._log.count("sniffer_stall", "stalled_frames", len(frames))
                frames = []
        self.delivered += len(frames)
        for f in active:
            if f.kind == "sniffer_garbage":
                frames = frames + self._garbage(t_s, f.rate_hz)
        return frames

    def _garbage(self, t_s: float, rate_hz: float) -> list[Frame]:
        if self._t_garbage_s is None:
            self._t_garbage_s = t_s
        n = int((t_s - self._t_garbage_s) * rate_hz)
        if n <= 0:
            return []
        self._t_garbage_s += n / rate_hz
        self._log.count("sniffer_garbage", "garbage_frames", n)
        return [garbage_frame(self._rng, t_s) for _ in range(n)]
