"""Frame sources for the mission (`frames_until(t_s)`), over the onboard sniffer readers.

- `LiveFrames`: a live monitor-mode interface; each frame is stamped with the
  vehicle time at which it was read (`LiveSource(clock=...)`), so frames and
  fixes share one clock.
- `ReplayFrames`: a pcap / pcapng capture replayed on the vehicle's clock: the
  capture's first frame is placed at the moment the replay starts (the mission
  start), and the rest keep their spacing.
"""

from __future__ import annotations

from collections.abc import Iterable

from cosim.frames import Frame


class LiveFrames:
    def __init__(self, live_source):
        self.source = live_source

    def frames_until(self, t_s: float) -> list[Frame]:
        return self.source.poll(0.0)


class ReplayFrames:
    def __init__(self, frames: Iterable[Frame], start_at_s: float | None = None):
        self.source = frames  # the capture (its .stats say what was skipped)
        self._it = iter(frames)
        self._offset: float | None = None
        self._start_at_s = start_at_s
        self._next: Frame | None = None
        self.exhausted = False
        self.error: str | None = None

    def _peek(self) -> Frame | None:
        if self._next is None and not self.exhausted:
            try:
                self._next = next(self._it)
            except StopIteration:
                self.exhausted = True
            except Exception as exc:  # a damaged capture: keep what was read, remember why it stopped
                self.exhausted = True
                self.error = str(exc)
        return self._next

    def frames_until(self, t_s: float) -> list[Frame]:
        out = []
        while (f := self._peek()) is not None:
            if self._offset is None:
                self._offset = (t_s if self._start_at_s is None else self._start_at_s) - f.t_s
            t = f.t_s + self._offset
            if t > t_s:
                break
            out.append(Frame(t, f.mac, f.rssi_dbm, f.seq, f.channel, f.ies))
            self._next = None
        return out
