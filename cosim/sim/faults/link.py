"""The in-memory MAVLink link, hurt: loss (all, or a percentage), latency and jitter,
reordering and corrupted bytes, each way or both.

A `FaultyEnd` wraps one `MemoryEnd` of `transport.memory_pipe`. One write is one
MAVLink packet (both endpoints write packet by packet), so a loss loses a whole
packet, as a radio does; a corrupted packet has one bit flipped, which MAVLink 2's
CRC catches (the parser drops it, and may lose what follows while it finds the next
start byte - as a real parser does). Delayed packets wait in a queue and are handed
over when due, at the reader's next read: latency with jitter may reorder them by
itself, and `reorder` holds a packet back by REORDER_HOLD_S so the ones after it
overtake it. All draws come from the one generator it is given (seeded).
"""

from __future__ import annotations

import heapq

from cosim.faults import LINK_KINDS
from cosim.sim.faults.log import FaultLog, Windows

REORDER_HOLD_S = 0.35  # a held-back packet arrives after those of the next three 10 Hz ticks
ONBOARD_WRITES = "to_vehicle"  # what the onboard end writes goes to the vehicle
VEHICLE_WRITES = "from_vehicle"


class FaultyEnd:
    """A transport end whose writes pass through the link faults of its direction."""

    def __init__(self, inner, direction: str, faults, rng, log: FaultLog):
        self.inner = inner
        self.description = f"{inner.description} (with faults)"
        self.direction = direction
        self._windows = Windows([f for f in faults if f.direction in ("both", direction)])
        self._rng = rng
        self._log = log
        self._queue: list[tuple[float, int, bytes]] = []
        self._n = 0
        self.peer: FaultyEnd | None = None

    @property
    def closed(self) -> bool:
        return self.inner.closed

    def clock(self) -> float:
        return self.inner.clock()

    def close(self) -> None:
        self.inner.close()

    def write(self, data: bytes) -> None:
        t = self.inner.clock()
        delay = 0.0
        for f in self._windows.active(t):
            key = f"{f.kind}.{self.direction}"
            if f.kind == "link_loss":
                self._log.count(key, "packets_lost")
                return
            if f.kind == "packet_loss" and self._rng.random() < f.percent / 100.0:
                self._log.count(key, "packets_lost")
                return
            if f.kind == "corrupt" and data and self._rng.random() < f.percent / 100.0:
                buf = bytearray(data)
                buf[int(self._rng.integers(len(buf)))] ^= 1 << int(self._rng.integers(8))
                data = bytes(buf)
                self._log.count(key, "packets_corrupted")
            elif f.kind == "latency":
                delay += f.latency_s + f.jitter_s * float(self._rng.random())
                self._log.count(key, "packets_delayed")
            elif f.kind == "reorder" and self._rng.random() < f.percent / 100.0:
                delay += REORDER_HOLD_S
                self._log.count(key, "packets_held_back")
        if delay == 0.0 and not self._queue:
            self.inner.write(data)
            return
        self._n += 1
        heapq.heappush(self._queue, (t + delay, self._n, data))

    def deliver_due(self) -> None:
        """Hand over the delayed packets whose time has come."""
        if not self._queue:
            return
        t = self.inner.clock()
        while self._queue and self._queue[0][0] <= t:
            self.inner.write(heapq.heappop(self._queue)[2])

    def read(self) -> bytes:
        if self.peer is not None:
            self.peer.deliver_due()
        return self.inner.read()


def faulty_pipe(vehicle_end, onboard_end, faults, rng, log: FaultLog) -> tuple[FaultyEnd, FaultyEnd]:
    """The two ends of a memory pipe with the link faults among `faults` (vehicle's, onboard's)."""
    link_faults = [f for f in faults if f.kind in LINK_KINDS]
    v = FaultyEnd(vehicle_end, VEHICLE_WRITES, link_faults, rng, log)
    o = FaultyEnd(onboard_end, ONBOARD_WRITES, link_faults, rng, log)
    v.peer, o.peer = o, v
    return v, o
